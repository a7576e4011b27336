"""The flight loop and the JSBSim wrapper: rates, ICs, aircraft, end reasons."""

import math

import numpy as np
import pytest
from flying import PAPER_IC, FunctionSource, fly, wobble

from flightnav.flightmodel.aircraft import (
    FT,
    KT,
    Aircraft,
    AircraftError,
    Controls,
    InitialConditions,
)
from flightnav.flightmodel.maneuvers import parse_maneuver
from flightnav.flightmodel.pilot import VirtualPilot


def test_initial_conditions_in_si():
    ac = Aircraft("c172p", 200)
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 1234.5, math.radians(321.0), 55.0)
    ac.initialize(ic)
    s = ac.state()
    assert s.lat_rad == pytest.approx(ic.lat_rad, abs=1e-12)
    assert s.lon_rad == pytest.approx(ic.lon_rad, abs=1e-12)
    assert s.h_m == pytest.approx(1234.5, abs=1e-6)  # ellipsoidal, not JSBSim's sea level
    assert s.airspeed_m_s == pytest.approx(55.0, rel=1e-9)
    assert math.degrees(s.heading_rad) == pytest.approx(321.0, abs=1e-9)
    assert abs(s.roll_rad) < math.radians(1) and abs(s.pitch_rad) < math.radians(5)  # trimmed level
    # unit constants are exact
    assert FT == 0.3048 and KT == pytest.approx(0.514444, rel=1e-6)


def test_rejects_bad_aircraft_and_rates():
    with pytest.raises(AircraftError, match="not a JSBSim stock aircraft"):
        Aircraft("c173", 200)
    for rate in (50, 2000):
        with pytest.raises(AircraftError, match="100 to 1000"):
            Aircraft("c172p", rate)


def test_untrimmable_start_is_a_clear_error():
    ac = Aircraft("c172p", 200)
    with pytest.raises(AircraftError, match="could not trim"):
        ac.initialize(InitialConditions(0.5, -1.6, 1000.0, 0.0, 150.0))  # 290 kt in a C172


@pytest.mark.parametrize("rate", [100, 1000])
def test_other_rates_fly_and_keep_the_file_contract(rate):
    sink, loop = fly(20.0, wobble, rate=rate, imu_rate=rate // 2 if rate == 1000 else rate, pilot_rate=25)
    truth, imu, pilot = sink.arrays()
    imu_rate = rate // 2 if rate == 1000 else rate
    assert loop.end[0] == "duration"
    assert truth["time_s"][-1] == pytest.approx(20.0)
    assert np.allclose(np.diff(truth["time_s"]), 1.0 / imu_rate)
    assert imu["dtheta_b"].shape[0] == truth["time_s"].shape[0] - 1
    assert pilot["time_s"].shape[0] == 20 * rate and np.allclose(np.diff(pilot["time_s"]), 1.0 / rate)


def test_block_size_does_not_change_the_flight():
    a, _ = fly(12.0, wobble, block_steps=200)
    b, _ = fly(12.0, wobble, block_steps=37)
    ta, ia, pa = a.arrays()
    tb, ib, pb = b.arrays()
    for k in ta:
        assert np.array_equal(ta[k], tb[k]), k
    assert np.array_equal(ia["dv_b"], ib["dv_b"]) and np.array_equal(pa["controls"], pb["controls"])


def test_f16_flies_with_the_virtual_pilot():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 3000.0, math.radians(90.0), 150.0)
    pilot = VirtualPilot([parse_maneuver({"type": "turn", "heading_deg": 180, "bank_deg": 40}),
                          parse_maneuver({"type": "hold", "duration_s": 30})], aircraft="f16")
    sink, loop = fly(60.0, ic=ic, aircraft="f16", source=pilot)
    assert loop.end[0] == "duration"
    truth, _, _ = sink.arrays()
    assert abs(truth["h_m"][-1] - 3000.0) < 50.0
    assert math.degrees(truth["euler_rad"][-1, 2]) == pytest.approx(180.0, abs=5.0)


def test_dive_into_terrain_ends_with_ground_impact():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 150.0, 0.0, 55.0)
    sink, loop = fly(120.0, lambda t, trim: Controls(0.0, -0.4, 0.0, trim.throttle), ic=ic)
    reason, detail = loop.end
    assert reason == "ground impact", loop.end
    assert "sinking" in detail
    truth, imu, _ = sink.arrays()
    assert truth["time_s"][-1] < 60.0 and truth["h_m"][-1] < 20.0
    assert sink.end[0] == "ground impact" and any(k == "end" for _, k, _ in sink.events)


def test_stall_spin_ends_before_or_at_the_ground():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 600.0, 0.0, 40.0)
    # full back stick, full rudder, power off: stall, spin, and fall
    sink, loop = fly(300.0, lambda t, trim: Controls(-1.0, 1.0, 1.0, 0.0) if t > 2 else trim, ic=ic)
    assert loop.end[0] in ("ground impact", "out of envelope"), loop.end
    assert loop.time_s < 300.0


def test_overspeed_ends_out_of_envelope():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 2000.0, 0.0, 55.0)
    # full power, nose down: the C172 passes Vne before the ground
    sink, loop = fly(300.0, lambda t, trim: Controls(0.0, -0.6, 0.0, 1.0), ic=ic)
    assert loop.end[0] == "out of envelope", loop.end
    assert "overspeed" in loop.end[1] or "load factor" in loop.end[1]


def test_parked_aircraft_is_not_a_crash():
    ic = InitialConditions(math.radians(29.0), math.radians(-95.0), 0.0, math.radians(321.0), 0.0, on_ground=True)
    sink, loop = fly(20.0, ic=ic)
    assert loop.end[0] == "duration"
    truth, _, _ = sink.arrays()
    assert np.ptp(truth["lat_rad"]) * 6.4e6 < 0.05  # it does not roll away (brakes on)


def test_stop_and_marks():
    ac = Aircraft("c172p", 200)
    ac.initialize(PAPER_IC)
    from flying import Collect

    from flightnav.app.loop import FlightLoop

    sink = Collect()
    loop = FlightLoop(ac, FunctionSource(), 200, 25, None, sinks=[sink])
    loop.advance(1000)
    loop.mark("mark", "user mark")
    loop.stop("stopped", "user quit")
    assert loop.advance(100) == 0
    reason, _ = loop.finish()
    assert reason == "stopped" and sink.end[0] == "stopped"
    assert sink.end[2] == pytest.approx(5.0)
    assert (5.0, "mark", "user mark") in sink.events


def test_written_properties_are_checked():
    from flightnav.flightmodel import aircraft as A

    for name in ("c172p", "f16"):
        ac = Aircraft(name, 200)  # raises if any written property is missing from the model
        for prop in A.CONTROL_PROPERTIES + A.IC_PROPERTIES:
            assert ac._pm.hasNode(prop)
    with pytest.raises(AircraftError, match="unknown JSBSim property"):
        ac._write("fcs/aileron-cmd-nrom", 0.5)  # JSBSim itself would silently create it
    assert not ac._pm.hasNode("fcs/aileron-cmd-nrom")
    with pytest.raises(AircraftError, match="ignored the write"):
        ac._write_checked("ic/geod-alt-ft", 3000.0)  # exists, but JSBSim ignores writes to it


def test_a_flight_that_cannot_start_leaves_no_file(tmp_path, monkeypatch):
    """The background writer's child starts before JSBSim loads the aircraft; when the
    aircraft then fails, the child ends without a file and the output's lock is let go."""
    from flightnav.app.run import fly_scenario
    from flightnav.app.scenario import load_scenario

    def fails(self, *args, **kwargs):
        raise AircraftError("trim failed (as a test)")

    monkeypatch.setattr(Aircraft, "initialize", fails)
    with pytest.raises(AircraftError):
        fly_scenario(load_scenario("maneuvers-short"), tmp_path / "f.h5", progress=False)
    assert list(tmp_path.iterdir()) == []
