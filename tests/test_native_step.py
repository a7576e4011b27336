"""The compiled flight loop (flightmodel.native_step, flightmodel.native_flight) against the
Python path it replaces: the same rows, controls, events and ends, bit for bit, and the
Python path wherever the compiled one cannot be trusted."""

from __future__ import annotations

import math
import types

import jsbsim
import numpy as np
import pytest
from flying import PAPER_IC, Collect, wobble

from flightnav.app.loop import FlightLoop, _ArrayRows, _ListRows
from flightnav.flightmodel import native_step
from flightnav.flightmodel.aircraft import SAMPLE_PROPERTIES, Aircraft, InitialConditions
from flightnav.flightmodel.input_sources import ScriptedStick
from flightnav.flightmodel.maneuvers import parse_maneuver
from flightnav.flightmodel.native_flight import FusedFlight
from flightnav.flightmodel.pilot import VirtualPilot

KNOWN = jsbsim.__version__ in native_step.KNOWN_LAYOUTS and __import__("sys").platform.startswith("linux")
needs_native = pytest.mark.skipif(not KNOWN, reason="no known jsbsim layout here: the Python path flies")


def _aircraft(native: bool, ic=PAPER_IC) -> Aircraft:
    ac = Aircraft("c172p", 200)
    ac.initialize(ic)
    if not native:
        ac.native = None
    return ac


def _fly(native: bool, source_factory, seconds: float, ic=PAPER_IC, block_steps=None, envelope=None, background=False):
    ac = _aircraft(native, ic)
    if envelope is not None:
        ac.envelope = envelope
    sink = Collect()
    loop = FlightLoop(ac, source_factory(), imu_rate_hz=200, pilot_rate_hz=25, duration_s=seconds, sinks=[sink],
                      block_steps=block_steps, background=background)
    end = loop.run()
    return loop, sink, end


def _same(a: Collect, b: Collect) -> None:
    for name in ("truth", "imu", "pilot"):
        xa, xb = getattr(a, name), getattr(b, name)
        assert len(xa) == len(xb), name
        for ba, bb in zip(xa, xb, strict=True):
            assert ba.keys() == bb.keys()
            for k in ba:
                assert np.array_equal(ba[k], bb[k]), f"{name}[{k!r}]"
    assert a.events == b.events
    assert a.end == b.end


def _pilot(maneuvers, tremor=0.01, seed=5):
    return lambda: VirtualPilot([parse_maneuver(m) for m in maneuvers], tremor=tremor, rng=np.random.default_rng(seed))


@needs_native
def test_this_jsbsim_flies_compiled():
    ac = _aircraft(True)
    assert ac.native is not None
    loop = FlightLoop(ac, _pilot([{"type": "hold", "duration_s": 5.0}])(), 200, 25, 1.0, sinks=[])
    assert isinstance(loop._rows, _ArrayRows) and isinstance(loop._fused, FusedFlight)


@needs_native
def test_compiled_steps_read_what_the_binding_reads():
    a, b = _aircraft(True), _aircraft(False)
    out = np.empty((3000, len(SAMPLE_PROPERTIES)))
    rows: list = []
    for k in range(0, 3000, 300):  # a stick that moves between calls
        c = wobble(k / 200.0, a.trim_controls)
        a.set_controls(c)
        b.set_controls(c)
        a.run_steps_into(out, k, 300)
        b.run_steps(300, rows.append)
    assert np.array_equal(out, np.array(rows))
    assert a.steps == b.steps == 3000


@needs_native
def test_scripted_stick_on_compiled_steps_gives_the_python_rows():
    def stick():
        t = np.linspace(0.0, 60.0, 61)
        return ScriptedStick(t, roll=0.2 * np.sin(0.3 * t), pitch=0.03 * np.sin(0.2 * t))

    la, a, _ = _fly(True, stick, 60.0)
    lb, b, _ = _fly(False, stick, 60.0)
    assert isinstance(la._rows, _ArrayRows) and la._fused is None
    assert isinstance(lb._rows, _ListRows)
    _same(a, b)


@needs_native
def test_virtual_pilot_compiled_gives_the_python_flight():
    # turns, climbs, a speed change, doublets and tremor: noise refills, maneuver changes
    # and tremor coefficients all go back to Python mid-block (the LAW exits)
    mans = [{"type": "hold", "duration_s": 20.0}, {"type": "roll_doublet", "amplitude_deg": 10.0, "period_s": 4.0},
            {"type": "turn", "heading_deg": 60.0, "bank_deg": 30.0}, {"type": "climb", "alt_m": 1100.0, "rate_m_s": 4.0},
            {"type": "speed", "airspeed_m_s": 48.0}, {"type": "s_turns", "count": 2, "half_period_s": 10.0},
            {"type": "wobble", "duration_s": 30.0}]
    la, a, end = _fly(True, _pilot(mans), 300.0, block_steps=170)  # blocks that cut through pilot ticks
    lb, b, _ = _fly(False, _pilot(mans), 300.0, block_steps=170)
    assert la._fused is not None and lb._fused is None
    assert end[0] == "duration"
    assert sum(e[1] == "maneuver" for e in a.events) == 7
    _same(a, b)
    assert la.state == lb.state and la.controls == lb.controls


@needs_native
def test_low_flight_and_ground_impact_go_through_python_ticks():
    # below 50 m above ground every tick is Python's (contact checks): a descent into the ground
    low = InitialConditions(math.radians(29.0), math.radians(-95.0), 120.0, math.radians(321.0), 55.0)
    mans = [{"type": "hold", "duration_s": 5.0}, {"type": "climb", "alt_m": 0.0, "rate_m_s": 6.0},
            {"type": "hold", "duration_s": 300.0}]
    la, a, end = _fly(True, _pilot(mans, tremor=0.0), 200.0, ic=low)
    lb, b, _ = _fly(False, _pilot(mans, tremor=0.0), 200.0, ic=low)
    assert end[0] == "ground impact", end
    _same(a, b)


@needs_native
@pytest.mark.parametrize("limit", ["cas", "nz", "h"])
def test_out_of_envelope_end_is_the_python_one(limit):
    # envelopes the paper flight leaves within a minute: the compiled loop hands that tick to
    # Python, whose end_reason ends the flight at the same step with the same words
    from flightnav.flightmodel.aircraft import Envelope

    env = {"cas": Envelope(max_cas_m_s=52.0, max_nz=5.7, min_nz=-2.8, max_h_m=8000.0),
           "nz": Envelope(max_cas_m_s=90.0, max_nz=1.1, min_nz=-2.8, max_h_m=8000.0),
           "h": Envelope(max_cas_m_s=90.0, max_nz=5.7, min_nz=-2.8, max_h_m=1010.0)}[limit]
    mans = [{"type": "hold", "duration_s": 3.0}, {"type": "speed", "airspeed_m_s": 58.0}, {"type": "turn", "heading_deg": 200.0,
            "bank_deg": 45.0}, {"type": "climb", "alt_m": 1200.0}]
    la, a, end = _fly(True, _pilot(mans, tremor=0.0), 300.0, envelope=env)
    lb, b, _ = _fly(False, _pilot(mans, tremor=0.0), 300.0, envelope=env)
    assert end[0] == "out of envelope", end
    _same(a, b)
    assert la.step == lb.step


def test_unknown_jsbsim_or_switched_off_flies_python(monkeypatch):
    ac = _aircraft(True)
    nodes = [ac._pm.get_node(p) for p in SAMPLE_PROPERTIES]
    assert native_step.native_stepper(ac.fdm, nodes, types.SimpleNamespace(__version__="9.9.9")) is None
    monkeypatch.setenv(native_step.ENV, "0")
    assert native_step.native_stepper(ac.fdm, nodes, jsbsim) is None
    assert _aircraft(True).native is None


@needs_native
def test_pointers_refuse_what_is_not_a_property_node():
    ac = _aircraft(True)
    with pytest.raises(ValueError):
        ac.native.pointers([ac.fdm])


@needs_native
def test_first_compiled_call_is_checked_against_the_binding(monkeypatch):
    from flightnav.flightmodel.aircraft import AircraftError

    ac = _aircraft(True)
    monkeypatch.setattr(ac, "sample", lambda: (0.0,) * len(SAMPLE_PROPERTIES))
    out = np.empty((10, len(SAMPLE_PROPERTIES)))
    with pytest.raises(AircraftError, match=native_step.ENV):
        ac.run_steps_into(out, 0, 10)


@needs_native
def test_first_compiled_flight_call_is_checked_against_the_binding(monkeypatch):
    from flightnav.flightmodel.aircraft import AircraftError

    ac = _aircraft(True)
    loop = FlightLoop(ac, _pilot([{"type": "hold", "duration_s": 5.0}])(), 200, 25, 2.0, sinks=[])
    assert loop._fused is not None
    monkeypatch.setattr(ac, "control_nodes", lambda: [ac._pm.get_node("fcs/aileron-cmd-norm")] * 4)  # not what it wrote
    with pytest.raises(AircraftError, match=native_step.ENV):
        loop.advance(20)


@needs_native
def test_heading_wrap_matches_python():
    # the compiled tick's heading is row[PSI] % 2 pi, as Aircraft.state computes it in Python
    from numba import njit

    @njit
    def wrap(a):
        out = np.empty_like(a)
        for i in range(a.size):
            out[i] = a[i] % (2.0 * math.pi)
        return out

    rng = np.random.default_rng(1)
    a = np.concatenate([rng.uniform(-20.0, 20.0, 20000), [0.0, -0.0, 2 * math.pi, -2 * math.pi, 1e-300, -1e-300]])
    assert np.array_equal(wrap(a), np.array([x % (2.0 * math.pi) for x in a.tolist()]))


@needs_native
def test_compiled_flight_cache_follows_the_law_it_compiles_in(tmp_path):
    # numba keys _fly's cache on native_flight.py alone; a changed _pilot_law.py (here: a
    # stamp that no longer matches the sources) must drop it, and the stamp is rewritten
    import pathlib

    from flightnav.flightmodel import native_flight

    where = pathlib.Path(native_flight._fly._cache._cache_path)
    stamp = where / "native_flight._fly.sources"
    if not stamp.is_file():
        pytest.skip("numba does not cache here")
    good = stamp.read_text()
    stamp.write_text("an older law")
    native_flight._flush_if_stale()
    assert stamp.read_text() == good
    la, a, _ = _fly(True, _pilot([{"type": "hold", "duration_s": 5.0}]), 3.0)
    lb, b, _ = _fly(False, _pilot([{"type": "hold", "duration_s": 5.0}]), 3.0)
    _same(a, b)


@needs_native
@pytest.mark.parametrize("name,h_m,v_m_s", [("737", 3000.0, 150.0), ("f16", 3000.0, 200.0)])
def test_other_aircraft_compiled_give_the_python_flight(name, h_m, v_m_s):
    # two engines (two throttle writes), another envelope and other gains
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), h_m, math.radians(321.0), v_m_s)
    out = []
    for native in (True, False):
        ac = Aircraft(name, 200)
        ac.initialize(ic)
        if not native:
            ac.native = None
        sink = Collect()
        src = VirtualPilot([parse_maneuver({"type": "turn", "heading_deg": 90.0}), parse_maneuver({"type": "roll_doublet"})],
                           tremor=0.01, rng=np.random.default_rng(2), aircraft=name)
        loop = FlightLoop(ac, src, 200, 25, 60.0, sinks=[sink])
        loop.run()
        out.append((sink, loop._fused is not None))
    assert out[0][1] and not out[1][1]
    _same(out[0][0], out[1][0])


@needs_native
def test_protection_events_are_the_python_ones():
    # an overspeed protection at 50 m/s calibrated engages at the start (55 m/s true at 1000 m)
    # and releases on the way down to 42 m/s: status bits beside valid controls, whose events
    # Python writes mid-block
    import dataclasses

    from flightnav.flightmodel.pilot import gains_for

    gains = dataclasses.replace(gains_for("c172p"), v_high=50.0)
    mans = [{"type": "hold", "duration_s": 3.0}, {"type": "speed", "airspeed_m_s": 42.0, "timeout_s": 60.0}]

    def pilot():
        return VirtualPilot([parse_maneuver(m) for m in mans], tremor=0.01, rng=np.random.default_rng(5), gains=gains)

    la, a, end = _fly(True, pilot, 90.0)
    lb, b, _ = _fly(False, pilot, 90.0)
    assert end[0] == "duration"
    kinds = [e[2].split(":")[0] for e in a.events if e[1] == "protection"]
    assert "overspeed" in kinds and "speed back in range" in kinds, a.events
    _same(a, b)


_MANEUVERS = [{"type": "hold", "duration_s": 5.0}, {"type": "roll_doublet", "amplitude_deg": 10.0, "period_s": 4.0},
              {"type": "turn", "heading_deg": 60.0, "bank_deg": 30.0}, {"type": "wobble", "duration_s": 20.0}]


def _sink_threads() -> list:
    import threading

    return [t for t in threading.enumerate() if t.name == "flightnav-sinks"]


@needs_native
def test_sink_thread_hands_over_the_same_blocks_and_events():
    # the sinks called from the loop's thread while the next block flies: the same blocks, in
    # the same order, the same events, and no thread left once the flight is finished
    la, a, end = _fly(True, _pilot(_MANEUVERS), 60.0, block_steps=100, background=True)
    assert la._fused is not None and end[0] == "duration"
    lb, b, _ = _fly(True, _pilot(_MANEUVERS), 60.0, block_steps=100)
    assert len(a.truth) == 2 * 60 + 1 and sum(e[1] == "maneuver" for e in a.events) == 4  # + the last row's
    _same(a, b)
    assert la.released_duration_s == lb.released_duration_s == 60.0
    assert not _sink_threads()


@needs_native
def test_a_sink_error_in_the_thread_ends_the_flight_with_it():
    class Failing(Collect):
        def on_block(self, b):
            if len(self.truth) == 3:
                raise OSError(28, "No space left on device")
            super().on_block(b)

    ac = _aircraft(True)
    sink = Failing()
    loop = FlightLoop(ac, _pilot(_MANEUVERS)(), 200, 25, 60.0, sinks=[sink], block_steps=100, background=True)
    with pytest.raises(OSError, match="No space left"):
        loop.run()
    assert len(sink.truth) == 3 and sink.end is None  # nothing reached the sink after the error
    assert loop.step <= 6 * 100  # found at the next block handed over, not at the end of the flight
    assert not _sink_threads()
