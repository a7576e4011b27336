"""Benchmark: the compiled SINS on a 5-hour, 200 Hz record (target: at most 1 s of wall time).

Times :class:`nav.sins.Sins` (``nav.kernels.sins_run``) over 3.6 million IMU samples, with
the paper's baro-damped vertical channel, and for comparison the two-sample/single-sample
algorithms and the free vertical channel; also the sensor error model (``nav.sensors
.ImuErrors``, paper preset) on the same record. Medians of ``--repeat`` runs, all in one
invocation. With ``FLIGHT.h5`` the record is that flight's increments (e.g. the paper flight),
otherwise a synthetic maneuvering one of the same length, and the whole ``flightnav replay``
of the flight is timed too.

    python bench/sins_speed.py                    # synthetic 5-hour record
    python bench/sins_speed.py flights/paper.h5   # a real flight, plus the full replay
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

from flightnav.nav import sensors as S  # noqa: E402
from flightnav.nav.sins import Sins  # noqa: E402


def _record(path: Path | None, n: int):
    if path is not None:
        from flightnav.app.flightfile import open_flight

        with open_flight(path) as f:
            dth, dv = f["imu/dtheta_b"], f["imu/dv_b"]
            t0 = {k: f.read(f"truth/{k}", 0, 1)[0] for k in ("lat_rad", "lon_rad", "h_m", "v_n", "q_nb")}
            h = f["truth/h_m"][1:]
            m = dth.shape[0] - dth.shape[0] % 2
            return dth[:m], dv[:m], h[:m], t0, float(f.attrs["imu_rate_hz"])
    rng = np.random.default_rng(0)
    ts = 1 / 200
    t = np.arange(n) * ts
    w = np.stack([0.05 * np.sin(0.7 * t), 0.02 * np.sin(0.31 * t), 0.01 * np.sin(0.2 * t)], axis=1)
    dth = w * ts + rng.normal(0, 1e-8, (n, 3))
    dv = np.tile([0.0, 0.0, 9.79 * ts], (n, 1)) + rng.normal(0, 1e-6, (n, 3))
    t0 = {"lat_rad": np.radians(29.0), "lon_rad": np.radians(-95.0), "h_m": 1000.0, "v_n": np.zeros(3), "q_nb": np.array([1.0, 0, 0, 0])}
    return dth, dv, np.full(n, 1000.0), t0, 200.0


def _time(fn, repeat: int) -> float:
    out = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight", nargs="?", type=Path, help="a flight file (default: a synthetic 5-hour record)")
    ap.add_argument("--samples", type=int, default=3_600_000, help="synthetic record length (default 5 h at 200 Hz)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()
    dth, dv, h, t0, hz = _record(args.flight, args.samples)
    ts = 1.0 / hz
    n = dth.shape[0]

    def run(algorithm="two-sample", vertical="baro"):
        s = Sins(t0["lat_rad"], t0["lon_rad"], t0["h_m"], t0["v_n"], t0["q_nb"], ts, algorithm=algorithm, vertical=vertical)
        s.run(dth, dv, None if vertical == "free" else h)

    run()  # compile / load the cache
    res = {
        "samples": n,
        "flight_s": n * ts,
        "sins_two_sample_baro_s": _time(run, args.repeat),
        "sins_single_sample_baro_s": _time(lambda: run("single-sample"), args.repeat),
        "sins_two_sample_free_s": _time(lambda: run(vertical="free"), args.repeat),
        "imu_errors_paper_s": _time(lambda: S.ImuErrors(S.load_imu_spec("paper"), ts, 1).apply(dth, dv), args.repeat),
    }
    if args.flight is not None:
        from flightnav.app.replay import ReplaySettings, replay

        res["replay_whole_s"] = _time(lambda: replay(args.flight, ReplaySettings()), max(1, args.repeat // 2))
    res["ns_per_sample_sins"] = res["sins_two_sample_baro_s"] / n * 1e9
    res["target_s"] = 1.0 * n / 3_600_000
    print(json.dumps(res, indent=2))
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
