"""The navigation pipeline (app.pipeline): source -> sensor stage -> navigators -> consumers."""

import numpy as np
import pytest

from flightnav.app import consumers as C
from flightnav.app import pipeline as P
from flightnav.app.flightfile import open_flight
from flightnav.app.navsetup import load_specs
from flightnav.app.run import derive_seeds, fly_scenario
from flightnav.app.scenario import load_scenario
from flightnav.app.sources import FlightFileSource
from flightnav.nav.integration import PairSolutions

SEEDS = derive_seeds(7)
CHOICE = {"imu": "tactical", "gnss": "paper", "baro": "default", "initial_errors": "default"}


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """60 s of maneuvering flight (12,000 IMU rows at 200 Hz), saved as a flight file."""
    out = tmp_path_factory.mktemp("pipeline") / "maneuvers60.h5"
    sc = load_scenario("maneuvers-short").with_overrides(duration_s=60.0)
    path, end, _ = fly_scenario(sc, out, progress=False, background_writer=False)
    assert end[0] == "duration"
    return path


class Solutions:
    """A test consumer: every solution of every navigator, and every aiding."""

    def __init__(self):
        self.sol, self.aiding = {}, []

    def consume(self, block, aiding, steps):
        self.aiding.append(aiding)
        for name, step in steps.items():
            self.sol.setdefault(name, []).append(step.solutions)

    def all(self, name):
        return PairSolutions.concatenate(self.sol[name])


def navigators(init, ts, specs, vertical="baro"):
    return [P.PureSinsNavigator(init, ts, vertical=vertical),
            P.SinsBdiiNavigator(init, ts, specs.imu, specs.initial, keep_covariance=True)]


def run(blocks, init, ts, specs, *, stage=None, vertical="baro"):
    """The replay's stages on ``blocks``; returns the consumers."""
    stage = stage or P.SensorStage(specs if vertical == "baro" else specs._replace(baro=None), SEEDS, ts)
    out = {"stats": C.ErrorStatistics(), "figs": C.FigureSeries(100), "epochs": C.EpochRecorder(), "all": Solutions()}
    P.Pipeline(stage, navigators(init, ts, specs, vertical), list(out.values())).run(blocks)
    return out


def simulated(flight, block_rows, vertical="baro"):
    specs = load_specs(CHOICE)
    with open_flight(flight) as fl:
        src = FlightFileSource(fl, block_rows)
        init = P.initial_state(src.start, specs.initial, SEEDS["initial_errors"])
        return run(src, init, src.ts, specs, vertical=vertical), init, src.ts


def assert_same_solutions(a, b):
    for name in ("sins", "sins_bdii"):
        x, y = a.all(name), b.all(name)
        for k in ("t", "pair", "pos", "v_n", "q_nb"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k), err_msg=f"{name} {k}")


@pytest.mark.parametrize("vertical", ["baro", "height-aid"])
def test_block_size_does_not_change_any_output(flight, vertical):
    one, _, _ = simulated(flight, 1 << 18, vertical)  # the whole flight in one block
    assert one["all"].all("sins").pair[-1] == 6000 and len(one["all"].sol["sins"]) == 1
    for rows in (1000, 333):  # even blocks, and odd ones whose SINS pairs straddle the blocks
        many, _, _ = simulated(flight, rows, vertical)
        assert len(many["all"].sol["sins"]) > 10
        assert_same_solutions(one["all"], many["all"])
        for name in ("sins", "sins_bdii"):
            np.testing.assert_array_equal(one["figs"].t(name), many["figs"].t(name))
            np.testing.assert_array_equal(one["figs"].errors(name).horizontal_m, many["figs"].errors(name).horizontal_m)
            for k in C.KEYS:  # streaming sums: block-wise, equal to the last bits
                a, b = one["stats"].stats[name][k], many["stats"].stats[name][k]
                assert a.count == b.count == 6000 and a.max == b.max and a.final == b.final
                assert b.sumsq == pytest.approx(a.sumsq, rel=1e-12)
        ea, eb = one["epochs"].result(), many["epochs"].result()
        assert set(ea) == set(eb) and {"nees", "err", "gyro_true", "nis", "innovation"} <= set(ea)
        for k in ea:
            np.testing.assert_array_equal(ea[k], eb[k], err_msg=k)
        assert one["stats"].n_fixes == many["stats"].n_fixes > 50


def measured_blocks(flight, block_rows):
    """The flight as a real log would give it: the sensor stage's measured increments, fixes and
    heights, and no reference."""
    specs = load_specs(CHOICE)
    with open_flight(flight) as fl:
        src = FlightFileSource(fl, block_rows)
        stage = P.SensorStage(specs, SEEDS, src.ts)
        out = []
        for b in src:
            a = stage.apply(b)
            out.append(P.Block(row0=b.row0, t_s=b.t_s, dtheta_b=a.dtheta_b, dv_b=a.dv_b, error_free=False,
                               reference=None, fixes=a.fixes, baro=a.baro))
        return out


class NoSensorErrors(P.SensorStage):
    def __init__(self, specs, ts):
        super().__init__(specs, SEEDS, ts)
        self.imu.apply = self.gnss.process = self.baro.process = self._not_called

    @staticmethod
    def _not_called(*args):
        raise AssertionError("the sensor stage corrupted measured increments")


def test_a_log_without_reference_gives_the_navigation_and_innovations_but_no_error_statistics(flight):
    sim, init, ts = simulated(flight, 1000)
    specs = load_specs(CHOICE)
    log = run(measured_blocks(flight, 1000), init, ts, specs, stage=NoSensorErrors(specs, ts))
    # the measured increments and recorded aiding pass through the sensor stage unchanged
    assert all(a.imu_error is None for a in log["all"].aiding)
    assert_same_solutions(sim["all"], log["all"])
    # no reference: no error statistics, no error series, no NEES; the innovations and NIS remain
    st = log["stats"]
    assert all(s.count == 0 for name in st.stats for s in st.stats[name].values())
    assert st.bdii.count == 0 and st.n_fixes == 0
    assert log["figs"].errors("sins") is None and log["figs"].t("sins").size == 60
    ep, ep_sim = log["epochs"].result(), sim["epochs"].result()
    assert not {"nees", "err", "gyro_true", "acc_true"} & set(ep)
    for k in ("t", "sigma", "innovation", "innovation_sigma", "nis", "accepted", "fix", "gyro_est"):
        np.testing.assert_array_equal(ep[k], ep_sim[k], err_msg=k)
    assert np.isfinite(ep["nis"][ep["fix"]]).all() and ep["fix"].sum() > 50
    # the track's mean comes from the solution when there is no reference (within the SINS's tens of metres)
    assert st.mean_lat_rad == pytest.approx(sim["stats"].mean_lat_rad, abs=1e-5) and st.mean_lat_rad != sim["stats"].mean_lat_rad


def test_live_outage_masks_measured_and_simulated_fixes_alike(flight):
    specs = load_specs(CHOICE)
    with open_flight(flight) as fl:
        src = FlightFileSource(fl, 1000)
        blocks = list(src)
    mask = [(20.0, 30.0)]
    sim = P.SensorStage(specs, SEEDS, src.ts)
    fx = [sim.apply(b, mask).fixes for b in blocks]
    t = np.concatenate([f.t for f in fx])
    valid = np.concatenate([f.valid for f in fx])
    np.testing.assert_array_equal(valid, ~((t >= 20.0) & (t < 30.0)))
    log = measured_blocks(flight, 1000)
    passed = [P.SensorStage(specs, SEEDS, src.ts).apply(b, mask).fixes for b in log]
    np.testing.assert_array_equal(np.concatenate([f.valid for f in passed]), valid)


def test_what_a_record_without_reference_cannot_do_is_one_line(flight):
    specs = load_specs(CHOICE)
    log = measured_blocks(flight, 1000)[:1]
    with open_flight(flight) as fl:
        src = FlightFileSource(fl, 1000)
        init = P.initial_state(src.start, None, 0)
    # error-free increments need the reference the sensor stage makes the aiding from
    stage = P.SensorStage(specs, SEEDS, src.ts)
    b = log[0]
    bad = P.Block(row0=0, t_s=b.t_s, dtheta_b=b.dtheta_b, dv_b=b.dv_b, error_free=True)
    with pytest.raises(P.PipelineError, match="without a reference") as exc:
        stage.apply(bad)
    assert "\n" not in str(exc.value)
    nav = P.PureSinsNavigator(init, src.ts, vertical="height-aid")
    with pytest.raises(P.PipelineError, match="height-aid needs a reference"):
        nav.step(b, stage.apply(b))
    # a log's own initial state is taken as it is (no initial errors drawn)
    assert init.lat == float(src.start["lat_rad"]) and init.h == float(src.start["h_m"])
