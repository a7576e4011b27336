"""Flown flights written from raw rows (``append(raw=...)``, journal version 2).

``flightnav run`` and ``fly`` hand the writer the flight loop's raw JSBSim rows; the writer (the
background writer in its child) makes the truth and imu rows with the loop's synthesizer. The
reference is the loop itself converting the same flight (its truth and imu blocks, as every
flight was written before): files and recoveries must hold the same rows to the bit.
"""

from __future__ import annotations

import os
import time

import h5py
import numpy as np
import pytest
from flightgen import die_after

from flightnav.app.flightfile import BackgroundFlightWriter, FlightWriter, journal, open_flight, recover, schema
from flightnav.app.loop import FlightLoop
from flightnav.app.run import derive_seeds, flight_header, make_source
from flightnav.app.scenario import load_scenario
from flightnav.flightmodel.aircraft import Aircraft
from flightnav.flightmodel.imu import ImuSynthesizer

SECONDS = 30.0


class Keep:
    """A sink keeping every block (it wants the truth: the loop converts)."""

    def __init__(self):
        self.blocks, self.events = [], []

    def on_block(self, block):
        self.blocks.append(block)

    def on_event(self, *e):
        self.events.append(e)

    def on_end(self, *a):
        pass


@pytest.fixture(scope="module")
def flown():
    sc = load_scenario("maneuvers-short").with_overrides(duration_s=SECONDS)
    seeds = derive_seeds(sc.seed)
    ac = Aircraft(sc.aircraft, sc.rates.sim_hz)
    ac.initialize(sc.initial, trim=sc.trim, freeze_fuel=sc.freeze_fuel)
    source = make_source(sc, seeds)
    keep = Keep()
    loop = FlightLoop(ac, source, sc.rates.imu_hz, sc.rates.pilot_hz, sc.duration_s, sinks=[keep])
    loop.run()
    blocks = keep.blocks
    cat = {g: {k: np.concatenate([getattr(b, g)[k] for b in blocks if getattr(b, g) is not None])
               for k in getattr(blocks[0], g)} for g in ("truth", "imu", "raw")}
    header = dict(**flight_header(sc, seeds), pilot_source="pilot")
    return blocks, cat, header, loop.released_duration_s


def _write(path, blocks, header, cls=FlightWriter, raw=True, upto=None):
    w = cls(path, **header)
    for b in blocks[:upto]:
        if raw:
            w.append(raw=b.raw, pilot=b.pilot)
        else:
            w.append(truth=b.truth, imu=b.imu, pilot=b.pilot)
        w.flush()
    return w


def _rows(path):
    with h5py.File(path, "r") as f:
        return {f"{g}/{k}": f[g][k][...] for g in ("truth", "imu", "pilot") for k in f[g]}


def _released(k: int) -> int:
    """Truth rows the synthesizer releases from ``k`` raw rows (whole pairs, from row 0)."""
    return 2 * ((k - 1) // 2) + 1


def test_raw_rows_make_the_loops_truth_and_imu(tmp_path, flown):
    blocks, cat, header, duration = flown
    ref = _write(tmp_path / "ref.h5", blocks, header, raw=False).close("duration")
    want = _rows(ref)
    assert want["truth/time_s"].shape[0] == _released(cat["raw"]["time_s"].shape[0])
    assert want["truth/time_s"][-1] == duration  # the loop's released duration, without converting
    for cls in (FlightWriter, BackgroundFlightWriter):
        path = _write(tmp_path / f"{cls.__name__}.h5", blocks, header, cls).close("duration")
        got = _rows(path)
        assert got.keys() == want.keys()
        for k in want:
            assert got[k].tobytes() == want[k].tobytes(), (cls.__name__, k)
        with open_flight(path) as fl:
            assert fl.attrs["samples"] == want["truth/time_s"].shape[0] and fl.attrs["duration_s"] == duration


def test_a_writer_takes_raw_rows_or_truth_rows(tmp_path, flown):
    blocks, _, header, _ = flown
    for cls in (FlightWriter, BackgroundFlightWriter):
        w = _write(tmp_path / f"{cls.__name__}.h5", blocks, header, cls, upto=2)
        with pytest.raises(ValueError, match="one or the other"):
            w.append(truth=blocks[2].truth, imu=blocks[2].imu)
        with pytest.raises(ValueError, match="not both"):
            w.append(truth=blocks[2].truth, raw=blocks[2].raw)
        with pytest.raises(ValueError, match="raw"):
            w.append(raw={"time_s": blocks[2].raw["time_s"], "raw": blocks[2].raw["raw"][:, :14],
                          "n_next": blocks[2].raw["n_next"]})
        w.close("duration")


@pytest.mark.parametrize("at", [0, 1, 2, 7, 100, 101])
def test_a_resumed_synthesizer_continues_to_the_bit(flown, at):
    """Cut at a pair's end (even truth row e) and resumed from raw row e and the velocities of
    rows e - 2 and e, the synthesizer releases what the uninterrupted one did."""
    _, cat, _, _ = flown
    raw = cat["raw"]
    whole_t, whole_i = ImuSynthesizer(200).feed_raw(raw["raw"], raw["time_s"], raw["n_next"])
    e = 2 * at
    v_back = whole_t["v_n"][e - 2:e + 1:2] if e >= 2 else None
    s = ImuSynthesizer.resumed(200, raw["raw"][e], raw["time_s"][e], raw["n_next"][e], v_back)
    t, i = s.feed_raw(raw["raw"][e + 1:], raw["time_s"][e + 1:], raw["n_next"][e + 1:])
    for k in whole_t:
        assert t[k].tobytes() == whole_t[k][e + 1:].tobytes(), k
    for k in whole_i:
        assert i[k].tobytes() == whole_i[k][e:].tobytes(), k


def _check(out, cat, k_raw):
    """The recovered file: every truth row the raw rows appended make, the loop's to the bit."""
    n = _released(k_raw)
    with open_flight(out) as fl:
        assert fl.shape("truth/time_s")[0] == n and fl.shape("imu/time_s")[0] == n - 1
        for name in ("time_s", "lat_rad", "v_n", "q_nb", "f_b", "omega_ib_b"):
            assert fl[f"truth/{name}"].tobytes() == cat["truth"][name][:n].tobytes(), name
        for name in ("time_s", "dtheta_b", "dv_b"):
            assert fl[f"imu/{name}"].tobytes() == cat["imu"][name][:n - 1].tobytes(), name
        assert fl.attrs["end_reason"] == "killed" and fl.attrs["samples"] == n


@pytest.mark.parametrize("how", ["never flushed", "flushed", "rotating journal"])
@pytest.mark.parametrize("upto", [1, 9, 17])
def test_sigkill_of_a_raw_writer_loses_nothing_appended(tmp_path, monkeypatch, flown, how, upto):
    """The ``.part`` holds the truth rows of whole chunks; the rest comes from the journal's raw
    rows, the synthesizer resumed at the seam (with a rotating journal, the segments before
    the seam are gone, so the seam must be where the writer left it)."""
    blocks, cat, header, _ = flown
    monkeypatch.setattr(schema, "CHUNK_ROWS", 640)
    if how == "rotating journal":
        monkeypatch.setattr(journal, "SEGMENT_BYTES", 20_000)  # a segment per block or so
    part = tmp_path / "f.h5.part"
    flush = how != "never flushed"

    def run():
        w = FlightWriter(tmp_path / "f.h5", **header)
        for b in blocks[:upto]:
            w.append(raw=b.raw, pilot=b.pilot)
            if flush:
                w.flush()
        return w

    die_after(run)
    segments = journal.journal_segments(part)
    assert segments
    if how == "rotating journal" and upto > 9:  # segments were deleted: the seam is past them
        assert segments[0][0] > 0
    k_raw = sum(b.raw["time_s"].shape[0] for b in blocks[:upto])
    _check(recover(part), cat, k_raw)


def test_the_seam_needs_the_raw_rows_the_writer_kept(tmp_path, monkeypatch, flown):
    """The writer deletes a journal segment only once the datasets hold two truth rows past its
    last raw row: a recovery right after any deletion still finds the raw row at its seam."""
    blocks, cat, header, _ = flown
    monkeypatch.setattr(schema, "CHUNK_ROWS", 200)  # chunk boundaries at block boundaries
    monkeypatch.setattr(journal, "SEGMENT_BYTES", 1)  # every append closes a segment
    part = tmp_path / "f.h5.part"
    checked = deleted = 0
    w = FlightWriter(tmp_path / "f.h5", **header)
    for b in blocks[:12]:
        w.append(raw=b.raw, pilot=b.pilot)
        w.flush()
        durable_truth, durable_imu = w._store.durable["truth"], w._store.durable["imu"]
        segments = journal.journal_segments(part)
        deleted = max(deleted, segments[0][0])
        d = min(durable_truth, durable_imu + 1)
        seam = max((d if d % 2 else d - 1) - 1, 0)
        starts = [r for seq, _ in segments for r in _segment_raw_starts(part, seq)]
        assert starts and starts[0] <= seam, (starts[:1], seam)  # the oldest raw row kept is at or before it
        checked += 1
    assert checked == 12 and deleted > 5  # segments did go
    w.close("duration")


def _segment_raw_starts(part, seq):
    path = journal.journal_path(part, seq)
    if not path.exists():
        return []
    data, off, out = path.read_bytes(), 0, []
    while (h := journal.parse_header(data, off)) is not None:
        kind, start, rows, _, nbytes, _ = h
        if kind == journal.KIND_RAW:
            out.append(start)
        off += journal.HEADER_BYTES + nbytes
    return out


def test_sigkill_of_the_background_writers_parent_keeps_every_pair(tmp_path, flown):
    """The parent killed: its child takes the journal's raw rows, makes their truth and imu
    rows and closes the ``.part``; nothing appended is lost."""
    blocks, cat, header, _ = flown
    part = tmp_path / "f.h5.part"

    def run():
        w = _write(tmp_path / "f.h5", blocks, header, BackgroundFlightWriter, upto=11)
        (tmp_path / "child").write_text(str(w.pid))
        return w

    die_after(run)
    child = int((tmp_path / "child").read_text())
    deadline = time.monotonic() + 60
    while _alive(child):  # the child exits once it has closed the .part
        assert time.monotonic() < deadline, "writer child did not exit after its parent died"
        time.sleep(0.02)
    with h5py.File(part, "r") as f:  # closed cleanly: a plain reader opens it
        assert "complete" not in f.attrs
    assert not journal.journal_segments(part)
    k_raw = sum(b.raw["time_s"].shape[0] for b in blocks[:11])
    _check(recover(part), cat, k_raw)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie of ours (not reaped yet) is not alive
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False
