"""Tests of flightnav.app.flightfile: the flightnav flight file (format version 1)."""

from __future__ import annotations

import math
import os
import pathlib
import signal
import subprocess
import sys
import time
import zlib

import h5py
import numpy as np
import pytest
from clitools import without_compile_note
from flightgen import IMU_ATTRS, INITIAL, META, SEEDS, block, die_after, imu_rows, pilot_rows, truth_rows

from flightnav.app.flightfile import (
    FORMAT,
    FORMAT_VERSION,
    BackgroundFlightWriter,
    FlightFileError,
    FlightWriter,
    WriterProcess,
    info,
    journal,
    open_flight,
    recover,
    recovery,
    schema,
    store,
)

ROOT = pathlib.Path(__file__).resolve().parents[1]
FLIGHTGEN = pathlib.Path(__file__).resolve().with_name("flightgen.py")



def new_writer(path, cls=FlightWriter, **meta_overrides):
    meta = dict(META, **meta_overrides)
    return cls(path, meta, INITIAL, SEEDS, IMU_ATTRS, "autopilot")


def write_flight(path, n_truth=1000, cls=FlightWriter, pieces=(1, 7, 64, 65, 200, 300), events=True,
                 flush=True):
    """Write truth rows 0..n_truth-1, imu rows 0..n_truth-2 and the pilot rows up to the last truth time
    in irregular blocks; return the writer (not closed)."""
    w = new_writer(path, cls)
    k_pilot = int(math.floor((n_truth - 1) / 200.0 * 120.0)) + 1
    a = i = 0
    while a < n_truth:
        b = min(n_truth, a + pieces[i % len(pieces)])
        i += 1
        ia, ib = max(0, a - 1), b - 1
        pa, pb = int(math.ceil(a * 0.6)), min(k_pilot, int(math.ceil(b * 0.6)))
        w.append(truth=truth_rows(a, b), imu=imu_rows(ia, ib) if ib > ia else None,
                 pilot=pilot_rows(pa, pb) if pb > pa else None)
        if flush and i % 3 == 0:
            w.flush()
        a = b
    if events:
        w.add_event(0.5, "gear", "gear down, 3 green")
        w.add_event(1.25, "ground impact", "vertical speed -3.2 m/s, ü")
    return w


def dump(path) -> dict:
    """Every attribute and dataset of an HDF5 file, as comparable Python values."""
    out = {}

    def visit(name, obj):
        out[f"{name}@attrs"] = {k: (v.tobytes() if isinstance(v, np.ndarray) else v) for k, v in obj.attrs.items()}
        if isinstance(obj, h5py.Dataset):
            data = obj[...]
            out[name] = (data.dtype.str, data.shape, data.tobytes() if data.dtype.kind != "O" else data.tolist())

    with h5py.File(path, "r") as f:
        out["/@attrs"] = dict(f.attrs.items())
        f.visititems(visit)
    return out


def journal_files(part) -> list:
    """Journal segments beside a .part."""
    return [p for _, p in journal.journal_segments(pathlib.Path(part))]


def journal_records(part) -> list:
    """``(path, offset, kind, start, rows, payload bytes)`` of every record of a .part's journal."""
    out = []
    for path in journal_files(part):
        data, off = path.read_bytes(), 0
        while (h := journal.parse_header(data, off)) is not None:
            kind, start, rows, _, nbytes, _ = h
            out.append((path, off, kind, start, rows, nbytes))
            off += journal.HEADER_BYTES + nbytes
    return out


def one_line_error(excinfo) -> str:
    msg = str(excinfo.value)
    assert msg and "\n" not in msg, repr(msg)
    return msg


def _recover_ignoring_the_lock(part, out):
    """``recover`` of a ``.part`` whose writer is alive, as if it had just been killed."""
    check = recovery.check_not_written
    recovery.check_not_written = lambda *a, **k: None
    try:
        return recover(part, out)
    finally:
        recovery.check_not_written = check


# --------------------------------------------------------------------------------------------
# Writing and reading
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("chunk_rows", [64, schema.CHUNK_ROWS])
def test_round_trip_bit_for_bit(tmp_path, monkeypatch, chunk_rows):
    monkeypatch.setattr(schema, "CHUNK_ROWS", chunk_rows)
    n = 1000
    path = write_flight(tmp_path / "f.h5", n).close("duration", "reached 5 s\nof flight")
    assert path == tmp_path / "f.h5"
    k = int(math.floor((n - 1) / 200.0 * 120.0)) + 1
    want = {"truth": truth_rows(0, n), "imu": imu_rows(0, n - 1), "pilot": pilot_rows(0, k)}
    with open_flight(path) as fl:
        for group, arrays in want.items():
            for name, a in arrays.items():
                got = fl[f"{group}/{name}"]
                assert got.dtype == np.float64 and got.shape == a.shape
                assert got.tobytes() == a.tobytes(), f"{group}/{name}"
        assert np.array_equal(fl.read("truth/v_n", 10, 20), want["truth"]["v_n"][10:20])
        assert fl.events == [(0.5, "gear", "gear down, 3 green"), (1.25, "ground impact", "vertical speed -3.2 m/s, ü")]
        a = fl.attrs
        assert a["format"] == FORMAT and a["format_version"] == 1 and FORMAT_VERSION == 2
        for key in ("flightnav_version", "jsbsim_version", "created_utc", "aircraft", "scenario_name",
                    "scenario_toml", "sim_rate_hz", "imu_rate_hz", "pilot_rate_hz", "seed"):
            assert a[key] == META[key], key
        assert (a["complete"], a["end_reason"], a["end_detail"]) == (1, "duration", "reached 5 s of flight")
        assert a["samples"] == n and a["duration_s"] == want["truth"]["time_s"][-1]
        assert fl.initial == {**INITIAL, "on_ground": 0}
        assert fl.seeds == SEEDS and fl.imu_attrs == IMU_ATTRS and fl.pilot_attrs == {"source": "autopilot"}
        assert fl.dataset_attrs("truth/v_n") == {
            "unit": "m/s", "frame": "ENU", "columns": "east,north,up",
            "description": "velocity relative to the Earth, resolved in n"}
        assert fl.columns("truth/q_nb") == ["w", "x", "y", "z"] and fl.dataset_attrs("truth/q_nb")["unit"] == "1"
        assert fl.columns("truth/euler_rad") == ["roll", "pitch", "heading"]
        assert fl.columns("pilot/controls") == ["roll", "pitch", "rudder", "throttle"]
        for name in fl.names:
            attrs = fl.dataset_attrs(name)
            assert {"unit", "frame", "description"} <= set(attrs), name
            assert ("columns" in attrs) == (len(fl.shape(name)) == 2), name
        with pytest.raises(KeyError):
            fl["truth/nope"]
    assert not journal_files(tmp_path / "f.h5.part")
    with h5py.File(path, "r") as f:  # plain HDF5 reader: layout promised by the docs
        assert journal.JOURNAL_GROUP not in f
        for group, cols in schema.SCHEMA.items():
            for c in cols:
                ds = f[group][c.name]
                if c.compress:
                    assert ds.compression == "gzip" and ds.compression_opts == 1 and ds.shuffle, ds.name
                else:
                    assert ds.compression is None, ds.name
                assert ds.chunks is not None and ds.maxshape[0] is None, ds.name


def test_rename_is_atomic(tmp_path):
    path = tmp_path / "sub" / "dir" / "f.h5"
    w = write_flight(path, 500)
    w.flush()
    assert not path.exists() and (tmp_path / "sub" / "dir" / "f.h5.part").exists()
    assert w.close("duration") == path
    assert path.exists() and not (tmp_path / "sub" / "dir" / "f.h5.part").exists()


def test_writer_refuses_existing_part(tmp_path):
    write_flight(tmp_path / "f.h5", 10).abort()
    with pytest.raises(FlightFileError) as e:
        new_writer(tmp_path / "f.h5")
    assert "flightnav recover" in one_line_error(e)


def test_append_programming_errors_raise_value_error(tmp_path):
    w = new_writer(tmp_path / "f.h5")
    good = block(0)
    missing = {k: v for k, v in good["truth"].items() if k != "v_n"}
    with pytest.raises(ValueError, match="lacks v_n"):
        w.append(truth=missing)
    with pytest.raises(ValueError, match="unknown"):
        w.append(truth={**good["truth"], "speed": good["truth"]["h_m"]})
    with pytest.raises(ValueError, match="rows differ"):
        w.append(imu={**good["imu"], "time_s": good["imu"]["time_s"][:-1]})
    with pytest.raises(ValueError, match="shape"):
        w.append(pilot={**good["pilot"], "controls": good["pilot"]["controls"][:, :3]})
    # a bad group in the same call writes nothing at all
    with pytest.raises(ValueError):
        w.append(truth=good["truth"], imu=missing)
    assert w.rows == {"truth": 0, "imu": 0, "pilot": 0, "events": 0}
    with pytest.raises(ValueError):
        new_writer(tmp_path / "g.h5", colour="red")
    w.close("duration")
    with pytest.raises(ValueError):
        w.append(**good)


def test_background_writer_gives_identical_file(tmp_path):
    a = write_flight(tmp_path / "a.h5", 9000, FlightWriter).close("ground impact", "at t=45 s")
    w = write_flight(tmp_path / "b.h5", 9000, BackgroundFlightWriter)
    assert w.pid != os.getpid()
    b = w.close("ground impact", "at t=45 s")
    assert b == tmp_path / "b.h5" and not (tmp_path / "b.h5.part").exists()
    assert dump(a) == dump(b)
    with pytest.raises(ValueError):
        w.flush()


def test_background_writer_flush_wait_and_abort(tmp_path):
    w = write_flight(tmp_path / "f.h5", 300, BackgroundFlightWriter)
    part = tmp_path / "f.h5.part"
    w.flush(wait=True)
    with h5py.File(part, "r", swmr=True) as f:  # in the datasets once acknowledged
        assert f["events/time_s"].shape == (2,)
        assert journal.JOURNAL_GROUP in f
    assert journal_files(part)                  # the 300 rows (less than a chunk) are in the journal
    with pytest.raises(FlightFileError) as e:   # its writer holds the lock
        recover(part, tmp_path / "live.h5")
    assert "still being written" in one_line_error(e) and not (tmp_path / "live.h5").exists()
    live = _recover_ignoring_the_lock(part, tmp_path / "live.h5")  # what a kill now would leave
    assert info(live)["samples"] == 300 and len(open_flight(live).events) == 2
    w.abort()
    assert part.exists() and not (tmp_path / "f.h5").exists()
    assert not journal_files(part)              # abort wrote the buffered rows to the .part itself
    with h5py.File(part, "r") as f:             # closed cleanly: a plain reader opens it
        assert f["truth/time_s"].shape == (300,)
    out = recover(part)
    assert info(out)["samples"] == 300


def test_background_writer_reports_child_errors(tmp_path):
    write_flight(tmp_path / "x.h5", 10).abort()
    with pytest.raises(FlightFileError) as e:  # the child fails to create the file
        new_writer(tmp_path / "x.h5", BackgroundFlightWriter)
    assert "flightnav recover" in one_line_error(e)
    w = new_writer(tmp_path / "f.h5", BackgroundFlightWriter)
    w._send(("no such request",))  # make the child fail
    with pytest.raises(FlightFileError) as e:
        w.flush(wait=True)
    one_line_error(e)
    with pytest.raises(FlightFileError):
        w.append(**block(0))
    with pytest.raises(FlightFileError):
        w.close("duration")
    assert w._proc.poll() is not None  # the child has exited


# --------------------------------------------------------------------------------------------
# open_flight errors
# --------------------------------------------------------------------------------------------


def _missing(tmp_path):
    return tmp_path / "missing.h5"


def _text(tmp_path):
    p = tmp_path / "notes.h5"
    p.write_text("this is not an HDF5 file\n")
    return p


def _truncated(tmp_path):
    good = write_flight(tmp_path / "good.h5", 5000).close("duration")
    p = tmp_path / "truncated.h5"
    data = good.read_bytes()
    p.write_bytes(data[: len(data) // 2])
    return p


def _foreign(tmp_path):
    p = tmp_path / "foreign.h5"
    with h5py.File(p, "w") as f:
        f["x"] = np.arange(10.0)
        f.attrs["title"] = "someone else's data"
    return p


def _future(tmp_path):
    p = write_flight(tmp_path / "future.h5", 100).close("duration")
    with h5py.File(p, "r+") as f:
        f.attrs["format_version"] = np.int64(FORMAT_VERSION + 1)
    return p


def _part(tmp_path):
    w = write_flight(tmp_path / "f.h5", 100)
    w.abort()
    return tmp_path / "f.h5.part"


def _renamed_part(tmp_path):
    p = tmp_path / "unfinished.h5"
    os.replace(_part(tmp_path), p)
    return p


@pytest.mark.parametrize("make, words", [
    (_missing, ["no such flight file"]),
    (_text, ["not an HDF5 file"]),
    (_truncated, ["truncated"]),
    (_foreign, ["not a flightnav flight file"]),
    (_future, ["version 3", "upgrade flightnav"]),
    (_part, ["unfinished", "flightnav recover"]),
    (_renamed_part, ["unfinished", "flightnav recover"]),
])
def test_open_flight_errors_are_one_line(tmp_path, make, words):
    p = make(tmp_path)
    with pytest.raises(FlightFileError) as e:
        open_flight(p)
    msg = one_line_error(e)
    assert str(p) in msg
    for w in words:
        assert w in msg, msg
    with pytest.raises(FlightFileError):
        info(p)


def test_missing_file_points_at_its_part(tmp_path):
    write_flight(tmp_path / "f.h5", 10).abort()
    with pytest.raises(FlightFileError) as e:
        open_flight(tmp_path / "f.h5")
    assert "flightnav recover" in one_line_error(e)


# --------------------------------------------------------------------------------------------
# recover
# --------------------------------------------------------------------------------------------


def test_recover_cuts_groups_to_consistent_lengths(tmp_path, monkeypatch):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    w = new_writer(tmp_path / "f.h5")
    n = 1000                                  # truth rows: 15 whole chunks + 40 rows of scratch
    w.append(truth=truth_rows(0, 600), imu=imu_rows(0, 700), pilot=pilot_rows(0, 500))
    w.flush()
    w.append(truth=truth_rows(600, n), imu=imu_rows(700, 1100), pilot=pilot_rows(500, 900))
    w.add_event(1.0, "gear", "down")
    w.add_event(100.0, "late", "after the last truth sample")
    w.abort()                                 # flushes, keeps the .part
    part = tmp_path / "f.h5.part"
    out = recover(part)
    assert out == tmp_path / "f.h5" and part.exists()
    t_last = (n - 1) / 200.0
    k = int(math.floor(t_last * 120.0)) + 1
    with open_flight(out) as fl:
        assert fl.shape("truth/time_s") == (n,) and fl.shape("truth/q_nb") == (n, 4)
        assert fl.shape("imu/dv_b") == (n - 1, 3)
        assert fl.shape("pilot/controls") == (k, 4)
        assert fl["pilot/time_s"][-1] <= t_last < (k / 120.0)
        for name, a in truth_rows(0, n).items():
            assert fl[f"truth/{name}"].tobytes() == a.tobytes(), name
        assert fl["imu/dtheta_b"].tobytes() == imu_rows(0, n - 1)["dtheta_b"].tobytes()
        assert fl.events == [(1.0, "gear", "down")]
        a = fl.attrs
        assert (a["complete"], a["end_reason"], a["samples"], a["duration_s"]) == (0, "killed", n, t_last)
        assert a["end_detail"].startswith("recovered by flightnav recover; last sample t=4.995")
        assert a["scenario_toml"] == META["scenario_toml"] and fl.seeds == SEEDS
        assert fl.imu_attrs == IMU_ATTRS and fl.pilot_attrs == {"source": "autopilot"}
    with h5py.File(out, "r") as f:
        assert f["truth/lat_rad"].compression == "gzip" and f["truth/v_n"].compression is None
    assert not (tmp_path / "f.h5.tmp").exists()


def test_recover_refusals(tmp_path):
    with pytest.raises(FlightFileError) as e:
        recover(tmp_path / "nothing.h5.part")
    assert "no such file" in one_line_error(e)
    part = _part(tmp_path)
    (tmp_path / "f.h5").write_text("precious")
    with pytest.raises(FlightFileError) as e:
        recover(part)
    assert "already exists" in one_line_error(e)
    assert (tmp_path / "f.h5").read_text() == "precious"
    out = recover(part, tmp_path / "other" / "g.h5")
    assert open_flight(out).attrs["samples"] == 100
    new_writer(tmp_path / "empty.h5").abort()
    with pytest.raises(FlightFileError) as e:
        recover(tmp_path / "empty.h5.part")
    assert "no truth samples" in one_line_error(e)
    with pytest.raises(FlightFileError) as e:
        recover(_foreign(tmp_path), tmp_path / "x.h5")
    assert "not a flightnav flight file" in one_line_error(e)


def _run_until_ready(tmp_path, mode):
    """Start the writer script (tests/flightgen.py); return (process, writer child pid, truth rows flushed at 'ready')."""
    proc = subprocess.Popen([sys.executable, str(FLIGHTGEN), str(tmp_path / "f.h5"), mode], stdout=subprocess.PIPE,
                            text=True, start_new_session=True)
    child_pid, flushed, deadline = 0, 0, time.monotonic() + 60
    try:
        for line in proc.stdout:
            word, _, value = line.partition(" ")
            if word == "pid":
                child_pid = int(value)
            elif word == "flushed":
                flushed = int(value)
            elif word.strip() == "ready":
                return proc, child_pid, flushed
            assert time.monotonic() < deadline
        raise AssertionError(f"writer script ended early with code {proc.wait()}")
    except BaseException:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
        raise


def _check_recovered(part, flushed_rows):
    out = recover(part)
    with open_flight(out) as fl:
        n = fl.shape("truth/time_s")[0]
        assert n >= flushed_rows
        for name, a in truth_rows(0, n).items():
            assert fl[f"truth/{name}"].tobytes() == a.tobytes(), name
        assert fl.shape("imu/time_s")[0] == n - 1
        assert fl["imu/dv_b"].tobytes() == imu_rows(0, n - 1)["dv_b"].tobytes()
        assert fl["pilot/time_s"][-1] <= fl["truth/time_s"][-1]
        assert fl.attrs["complete"] == 0 and fl.attrs["end_reason"] == "killed" and fl.attrs["samples"] == n
    d = info(out)
    assert d["complete"] is False and d["samples"] == n and d["end_reason"] == "killed"
    assert d["duration_s"] == (n - 1) / 200.0
    return n


def test_sigkill_mid_write_then_recover(tmp_path):
    proc, _, flushed = _run_until_ready(tmp_path, "plain")
    try:
        time.sleep(0.05)                      # let it write on: the kill lands mid-append or mid-flush
        for line in iter(proc.stdout.readline, ""):  # rows flushed up to the kill
            if line.startswith("flushed"):
                flushed = int(line.split()[1])
                if flushed >= 6000 + 200 * 10:
                    break
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL
    part = tmp_path / "f.h5.part"
    assert part.exists() and not (tmp_path / "f.h5").exists()
    with pytest.raises(FlightFileError) as e:
        open_flight(part)
    assert "flightnav recover" in one_line_error(e)
    with pytest.raises(OSError):
        h5py.File(part, "r")                  # what a plain reader sees: the writer never closed
    n = _check_recovered(part, flushed)
    assert n >= 8000


def test_sigkill_of_background_writer_parent_loses_nothing_sent(tmp_path):
    proc, child, sent = _run_until_ready(tmp_path, "background")
    try:
        assert child > 0
        os.kill(proc.pid, signal.SIGKILL)    # the parent only: the child must drain and close the .part
        proc.wait()
        sent = _said_flushed(proc.stdout, sent)  # lines printed before the kill
        deadline = time.monotonic() + 30
        while _alive(child):
            assert time.monotonic() < deadline, "writer child did not exit after its parent died"
            time.sleep(0.05)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        proc.stdout.close()
    part = tmp_path / "f.h5.part"
    with h5py.File(part, "r") as f:          # closed cleanly: a plain reader opens it
        assert "complete" not in f.attrs
    n = _check_recovered(part, sent)
    # everything sent was written, nothing more (a kill between an append and its line leaves
    # that one block more than the script said)
    assert n in (sent, sent + 200), (n, sent)


def test_background_child_survives_a_sigterm_to_its_process_group(tmp_path):
    """What ``timeout``, systemd, Slurm and ``docker stop`` send: SIGTERM to every process of
    the group. This caller has no handler and dies of it; the child must not die with it, but
    take what the journal holds, close the ``.part`` cleanly and exit (it does not linger)."""
    proc, child, sent = _run_until_ready(tmp_path, "background")
    try:
        assert child > 0
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait()
        assert proc.returncode == -signal.SIGTERM
        sent = _said_flushed(proc.stdout, sent)  # lines printed before the signal
        deadline = time.monotonic() + 30
        while _alive(child):
            assert time.monotonic() < deadline, "writer child did not exit after its parent died"
            time.sleep(0.05)
    finally:
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
        proc.stdout.close()
    part = tmp_path / "f.h5.part"
    with h5py.File(part, "r") as f:          # closed cleanly by the child: a plain reader opens it
        assert "complete" not in f.attrs
    assert not journal_files(part) and not (tmp_path / "f.h5.lock").exists()
    assert _check_recovered(part, sent) in (sent, sent + 200)  # (a signal between an append and its line)


def _said_flushed(stdout, sent: int) -> int:
    """The rows the writer script last said it had appended (its last whole ``flushed N`` line)."""
    for line in stdout:
        parts = line.split()
        if len(parts) == 2 and parts[0] == "flushed" and line.endswith("\n"):
            sent = int(parts[1])
    return sent


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


# --------------------------------------------------------------------------------------------
# The journal: every appended row survives a SIGKILL, wherever it lands
# --------------------------------------------------------------------------------------------


def _five_blocks(path, flush=True):
    """Write blocks 0..4 (truth rows 0..999, imu 0..998, pilot 0..599) and an event; return the writer."""
    w = new_writer(path)
    for i in range(5):
        w.append(**block(i))
        if flush:
            w.flush()
    w.add_event(0.5, "gear", "down")
    return w


@pytest.mark.parametrize("how", ["never flushed", "flushed", "rotating journal"])
def test_sigkill_loses_nothing_appended(tmp_path, monkeypatch, how):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    if how == "rotating journal":
        monkeypatch.setattr(journal, "SEGMENT_BYTES", 4096)
    part = tmp_path / "f.h5.part"
    die_after(lambda: _five_blocks(tmp_path / "f.h5", flush=how != "never flushed"))
    with pytest.raises(OSError):
        h5py.File(part, "r")                  # killed, not closed
    assert journal_files(part)
    if how == "rotating journal":  # the segments holding only flushed rows were deleted
        assert journal.journal_path(part, 0) not in journal_files(part) and len(journal_files(part)) <= 3
    assert _check_recovered(part, 1000) == 1000
    with open_flight(tmp_path / "f.h5") as fl:
        assert fl.events == [(0.5, "gear", "down")] and fl.shape("pilot/time_s") == (600,)


@pytest.mark.parametrize("at", [1, 3])
def test_sigkill_between_flush_and_journal_deletion(tmp_path, monkeypatch, at):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    monkeypatch.setattr(journal, "SEGMENT_BYTES", 4096)  # one segment per block
    monkeypatch.setattr(store.Store, "reclaimable", lambda self: False)  # only the explicit flush deletes
    part = tmp_path / "f.h5.part"

    def run():
        unlink, calls = pathlib.Path.unlink, []

        def dying_unlink(self, *args, **kw):
            if ".journal." in self.name:
                calls.append(self)
                if len(calls) == at:
                    os.kill(os.getpid(), signal.SIGKILL)
            return unlink(self, *args, **kw)

        pathlib.Path.unlink = dying_unlink
        w = _five_blocks(tmp_path / "f.h5", flush=False)
        w.flush()  # the HDF5 flush, then the deletion of segments 0..4, killed at the at-th
        return w

    die_after(run)
    assert [p.name[-6:] for p in journal_files(part)] == [f"{s:06d}" for s in range(at - 1, 6)]
    assert _check_recovered(part, 1000) == 1000


def test_sigkill_of_background_child_loses_nothing_appended(tmp_path):
    w = new_writer(tmp_path / "f.h5", BackgroundFlightWriter)
    for i in range(30):
        w.append(**block(i))
        w.flush()
    w.add_event(1.0, "gear", "down")
    os.kill(w.pid, signal.SIGKILL)           # the child may not even have read the last rows
    w._proc.wait(timeout=30)
    with pytest.raises(FlightFileError) as e:
        w.append(**block(30))
    assert "flightnav recover" in one_line_error(e)
    w.abort()
    assert _check_recovered(tmp_path / "f.h5.part", 6000) == 6000
    with open_flight(tmp_path / "f.h5") as fl:
        assert fl.events == [(1.0, "gear", "down")]


@pytest.mark.parametrize("cut", ["header", "payload"])
def test_recover_drops_a_torn_last_record(tmp_path, monkeypatch, cut):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    part = tmp_path / "f.h5.part"

    def run():
        w = _five_blocks(tmp_path / "f.h5")
        w.append(truth=truth_rows(1000, 1020), imu=imu_rows(999, 1019), pilot=pilot_rows(600, 612))
        return w

    die_after(run)
    assert info(recover(part, tmp_path / "whole.h5"))["samples"] == 1020
    path, off, kind, start, rows, nbytes = [r for r in journal_records(part) if r[2] == 0][-1]
    assert (start, rows) == (1000, 20)
    # what a kill in the middle of the last writev leaves: the file ends inside a record
    os.truncate(path, off + (journal.HEADER_BYTES // 2 if cut == "header" else journal.HEADER_BYTES + nbytes // 2))
    assert _check_recovered(part, 1000) == 1000  # 960 rows from the datasets, 40 from the journal


def _corrupt_byte(path, offset):
    with open(path, "r+b") as f:
        f.seek(offset)
        b = f.read(1)
        f.seek(offset)
        f.write(bytes([b[0] ^ 0xFF]))


def test_recover_stops_at_a_damaged_record_but_keeps_the_datasets_rows(tmp_path, monkeypatch):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    part = tmp_path / "f.h5.part"
    die_after(lambda: _five_blocks(tmp_path / "f.h5"))
    path, off, _, _, _, nbytes = [r for r in journal_records(part) if r[2] == 0 and r[3] == 400][0]
    _corrupt_byte(path, off + journal.HEADER_BYTES + nbytes // 2)  # its crc32 no longer matches
    # the journal now ends at truth row 400, but the 15 flushed chunks (960 rows) still count
    assert _check_recovered(part, 960) == 960


def test_recover_ignores_another_runs_journal(tmp_path, monkeypatch):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    part = tmp_path / "f.h5.part"
    die_after(lambda: _five_blocks(tmp_path / "f.h5"))
    seg = journal_files(part)[0]
    data = bytearray(seg.read_bytes())
    other = os.urandom(16)
    head = journal.record_header(journal.KIND_HEAD, 0, 0, journal.JOURNAL_VERSION, 16, zlib.crc32(other))
    data[:journal.HEADER_BYTES + 16] = head + other
    seg.write_bytes(bytes(data))
    assert _check_recovered(part, 960) == 960  # the datasets' rows only


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
def test_long_appends_are_split_into_records(tmp_path, monkeypatch, cls):
    monkeypatch.setattr(journal, "RECORD_ROWS", 300)
    n = 5000
    w = new_writer(tmp_path / "f.h5", cls)
    w.append(truth=truth_rows(0, n), imu=imu_rows(0, n - 1), pilot=pilot_rows(0, 3000))
    part = tmp_path / "f.h5.part"
    recs = [r for r in journal_records(part) if r[2] == 0]
    assert [r[3] for r in recs] == list(range(0, n, 300)) and max(r[4] for r in recs) == 300
    assert info(_recover_ignoring_the_lock(part, tmp_path / "live.h5"))["samples"] == n
    path = w.close("duration")
    with open_flight(path) as fl:
        for name, a in truth_rows(0, n).items():
            assert fl[f"truth/{name}"].tobytes() == a.tobytes(), name
        assert fl["imu/dv_b"].tobytes() == imu_rows(0, n - 1)["dv_b"].tobytes()


def test_writer_deletes_stale_journal_segments(tmp_path):
    part = tmp_path / "f.h5.part"
    for seq in (0, 7):
        journal.journal_path(part, seq).write_bytes(b"left by a run whose .part was deleted")
    path = write_flight(tmp_path / "f.h5", 1000).close("duration")
    assert not journal_files(part) and info(path)["samples"] == 1000


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
@pytest.mark.parametrize("flush", [True, False], ids=["flush", "no-flush"])
def test_journal_stays_short_and_goes_at_close(tmp_path, monkeypatch, cls, flush):
    monkeypatch.setattr(journal, "SEGMENT_BYTES", 256 << 10)  # about 5 blocks a segment
    part = tmp_path / "f.h5.part"
    w = new_writer(tmp_path / "f.h5", cls)
    most = 0
    for i in range(150):                     # 30,000 rows: about 30 segments' worth
        w.append(**block(i))
        if flush:
            w.flush()
        if cls is FlightWriter or i % 10 == 9:
            if cls is BackgroundFlightWriter:
                w.flush(wait=True)           # the child has caught up and deleted what it could
            most = max(most, len(journal_files(part)))
    # the rows of each group's unfinished chunk (4096 rows, about 4 segments) and the current one
    assert 2 <= most <= 8
    path = w.close("duration")
    assert not journal_files(part)
    with open_flight(path) as fl:
        for name, a in truth_rows(0, 30000).items():
            assert fl[f"truth/{name}"].tobytes() == a.tobytes(), name
        assert fl["pilot/controls"].tobytes() == pilot_rows(0, 18000)["controls"].tobytes()


# --------------------------------------------------------------------------------------------
# The writer's lock, the final rename, truncated files
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
def test_the_writer_holds_a_lock_while_it_writes(tmp_path, cls):
    path, part, lock = tmp_path / "f.h5", tmp_path / "f.h5.part", tmp_path / "f.h5.lock"
    w = write_flight(path, 300, cls)
    assert lock.exists()
    for other in (FlightWriter, BackgroundFlightWriter):  # a second writer to the same path
        with pytest.raises(FlightFileError) as e:
            new_writer(path, other)
        msg = one_line_error(e)
        assert "a flight is still being written to it" in msg and f"process {os.getpid()}" in msg, msg
        assert "earlier run" not in msg
    with pytest.raises(FlightFileError) as e:
        recover(part)
    assert "a flight is still being written to it" in one_line_error(e)
    with pytest.raises(FlightFileError) as e:
        open_flight(part)
    assert "still being written" in one_line_error(e)
    assert not path.exists() and part.exists()
    assert w.close("duration") == path
    assert not lock.exists() and info(path)["samples"] == 300
    new_writer(tmp_path / "g.h5", cls).abort()   # abort lets go of the lock too
    assert not (tmp_path / "g.h5.lock").exists() and (tmp_path / "g.h5.part").exists()


def test_a_writer_process_started_early(tmp_path):
    """``WriterProcess``: the child started before the flight holds the output's lock, writes
    the same file once a writer takes it, and, cancelled, leaves no file and no lock."""
    path, lock = tmp_path / "f.h5", tmp_path / "f.h5.lock"
    early = WriterProcess(path)
    assert lock.exists()
    with pytest.raises(FlightFileError) as e:     # the lock is taken from the start
        new_writer(path)
    assert "a flight is still being written to it" in one_line_error(e)
    with pytest.raises(ValueError):               # a child is started for one path
        BackgroundFlightWriter(tmp_path / "g.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot", process=early)
    w = BackgroundFlightWriter(path, META, INITIAL, SEEDS, IMU_ATTRS, "pilot", process=early)
    assert w.pid == early.proc.pid
    with pytest.raises(ValueError):               # and taken once
        BackgroundFlightWriter(path, META, INITIAL, SEEDS, IMU_ATTRS, "pilot", process=early)
    w.append(**block(0))
    w.append(**block(1))
    early.cancel()                                # a no-op once taken
    assert w.close("duration") == path and info(path)["samples"] == 400
    assert not lock.exists()
    other = tmp_path / "h.h5"
    unused = WriterProcess(other)
    pid = unused.proc.pid
    unused.cancel()
    assert unused.proc.poll() is not None and unused.proc.pid == pid
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.h5"]  # no file, no .part, no lock
    new_writer(other).abort()                     # the lock was let go


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
def test_discard_leaves_no_file_unless_something_was_written(tmp_path, cls):
    """``discard()``: a flight that could not start leaves nothing; once rows are in, it keeps
    them as ``abort()`` does."""
    kw = {"wait": False} if cls is BackgroundFlightWriter else {}
    w = cls(tmp_path / "f.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot", **kw)
    w.discard()
    assert list(tmp_path.iterdir()) == []
    w.discard()  # idempotent
    w = cls(tmp_path / "g.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot", **kw)
    w.append(**block(0))
    w.discard()
    assert info(recover(tmp_path / "g.h5.part"))["samples"] == 200


def test_a_writer_that_does_not_wait_reports_its_start_at_the_first_call(tmp_path):
    """``wait=False``: the child creates the ``.part`` while the caller goes on; a failure
    there (here: a ``.part`` left by an earlier run) is raised at the first call, and nothing
    of the earlier run is touched."""
    (tmp_path / "f.h5.part").write_bytes(b"earlier run")
    w = BackgroundFlightWriter(tmp_path / "f.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot", wait=False)
    with pytest.raises(FlightFileError) as e:
        w.append(**block(0))
    assert "already exists" in one_line_error(e) and "flightnav recover" in one_line_error(e)
    assert (tmp_path / "f.h5.part").read_bytes() == b"earlier run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.h5.part"]  # no lock left either
    w = BackgroundFlightWriter(tmp_path / "g.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot", wait=False)
    for i in range(3):
        w.append(**block(i))
    assert w.close("duration") == tmp_path / "g.h5" and info(tmp_path / "g.h5")["samples"] == 600


def test_a_killed_writer_holds_no_lock(tmp_path, monkeypatch):
    monkeypatch.setattr(schema, "CHUNK_ROWS", 64)
    path, part, lock = tmp_path / "f.h5", tmp_path / "f.h5.part", tmp_path / "f.h5.lock"
    die_after(lambda: _five_blocks(path))
    assert lock.exists()                     # the name stays; the kernel dropped the lock
    with pytest.raises(FlightFileError) as e:
        new_writer(path)
    msg = one_line_error(e)
    assert "earlier run" in msg and "flightnav recover" in msg and "still being written" not in msg
    lock.write_text("")                      # as the killed run left it
    assert _check_recovered(part, 1000) == 1000
    assert not lock.exists()                 # recover removed the stale name


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
def test_close_never_replaces_a_file_that_appeared_meanwhile(tmp_path, cls):
    path, part = tmp_path / "f.h5", tmp_path / "f.h5.part"
    w = write_flight(path, 300, cls)
    path.write_text("precious")              # appears while the flight is written
    (tmp_path / "f-2.h5").write_text("also precious")
    saved = w.close("duration")
    assert saved == tmp_path / "f-3.h5" and info(saved)["samples"] == 300
    assert path.read_text() == "precious" and (tmp_path / "f-2.h5").read_text() == "also precious"
    assert not part.exists() and not (tmp_path / "f.h5.lock").exists()
    w = cls(path, META, INITIAL, SEEDS, IMU_ATTRS, "autopilot", overwrite=True)
    w.append(**block(0))
    assert w.close("duration") == path and info(path)["samples"] == 200  # replaced, as asked


@pytest.mark.parametrize("cls", [FlightWriter, BackgroundFlightWriter])
def test_writer_refuses_a_directory(tmp_path, cls):
    (tmp_path / "f.h5").mkdir()
    with pytest.raises(FlightFileError) as e:
        new_writer(tmp_path / "f.h5", cls)
    assert "is a directory" in one_line_error(e)
    assert [p.name for p in tmp_path.iterdir()] == ["f.h5"]


def test_recover_refuses_a_truncated_part_at_once(tmp_path):
    """In a SWMR read HDF5 skips its end-of-file check and retries reads past the end for
    ever (ignoring Ctrl-C): the size is checked against the superblock first."""
    part = tmp_path / "f.h5.part"
    die_after(lambda: _five_blocks(tmp_path / "f.h5"))  # what a SIGKILL leaves
    data = part.read_bytes()
    part.write_bytes(data[: len(data) // 2])
    p = subprocess.run([sys.executable, "-m", "flightnav.app.cli", "recover", str(part)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)  # a guard only: the refusal takes a fraction of a second
    err = without_compile_note(p.stderr)
    assert p.returncode == 2 and err and "\n" not in err and "Traceback" not in err, (p.returncode, p.stderr)
    assert "truncated" in err and str(part) in err, err
    assert not (tmp_path / "f.h5").exists() and not (tmp_path / "f.h5.tmp").exists()


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


def test_info_fields(tmp_path):
    path = write_flight(tmp_path / "f.h5", 1000).close("duration", "", duration_s=5.0)
    d = info(path)
    assert d["format_version"] == 1 and d["aircraft"] == "c172p" and d["scenario_name"] == "unit test"
    assert d["duration_s"] == 5.0 and d["samples"] == 1000 and d["imu_samples"] == 999
    assert d["sim_rate_hz"] == 120.0 and d["imu_rate_hz"] == 200.0 and d["pilot_rate_hz"] == 120.0
    assert d["end_reason"] == "duration" and d["complete"] is True
    assert d["created_utc"] == "2026-05-09T07:35:25Z" and d["seed"] == 20260509
    assert d["file_size_bytes"] == path.stat().st_size > 0
    assert d["events"] == 2
    s = d["start"]
    assert s["lat_deg"] == pytest.approx(math.degrees(0.5)) and s["lon_deg"] == pytest.approx(math.degrees(2.0))
    assert s["alt_m"] == 1000.0 and s["heading_deg"] == pytest.approx(math.degrees(1.5))
    assert s["airspeed_m_s"] == 55.0 and s["on_ground"] is False


def test_defaults_for_created_utc_and_version(tmp_path):
    meta = {k: v for k, v in META.items() if k not in ("created_utc", "flightnav_version")}
    p = FlightWriter(tmp_path / "f.h5", meta, INITIAL, SEEDS, IMU_ATTRS, "joystick").close("quit")
    d = info(p)
    assert d["created_utc"].endswith("Z") and len(d["created_utc"]) == 20
    assert d["flightnav_version"] and d["samples"] == 0 and d["duration_s"] == 0.0


def test_the_part_is_written_back_as_it_grows(tmp_path, monkeypatch):
    """The writer has the ``.part``'s data written to the disk every SYNC_BYTES, so that the
    fsync at close has only the rest to write; the rows are the same as without it."""
    synced = []
    monkeypatch.setattr(store, "SYNC_BYTES", 1 << 16)
    monkeypatch.setattr(store, "datasync", lambda p: synced.append(os.path.getsize(p)))
    w = FlightWriter(tmp_path / "f.h5", META, INITIAL, SEEDS, IMU_ATTRS, "pilot")
    for i in range(120):  # 24,000 truth rows: six whole chunks of each dataset
        w.append(**block(i))
        w.flush()
    path = w.close("duration")
    assert len(synced) >= 5 and all(b - a >= 1 << 16 for a, b in zip(synced[:-1], synced[1:], strict=True))
    with h5py.File(path, "r") as f:
        assert np.array_equal(f["truth/time_s"][()], truth_rows(0, 24000)["time_s"])
