"""Export -> import -> replay over ten seeds (slow: a few minutes; `pytest -q -m slow`).

The issue's statistical check, as bench/interop_roundtrip.py runs it on an hour of the paper
flight: a simulated flight exported as KF-GINS text with paper-grade errors (seed i), imported
back and replayed as a measured flight with the same initial errors, has the direct replay's
SINS/BDII horizontal RMS within 10% over the seeds, and its 9-state NEES stays in band.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("interop_roundtrip", ROOT / "bench" / "interop_roundtrip.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_kf_gins_round_trip_keeps_the_filters_accuracy_over_ten_seeds(tmp_path):
    from flying import fly_file

    class _Factory:  # fly_file wants a tmp_path_factory
        def mktemp(self, name):
            d = tmp_path / name
            d.mkdir()
            return d

    flight = fly_file(_Factory(), "paper", 1200)
    r = _bench().accuracy("kf-gins", flight, 10, tmp_path)
    assert r["ratio"] == pytest.approx(1.0, abs=0.10)
    assert 0.5 * 9 < r["nees_mean"] < 1.5 * 9
    assert r["nees_fraction_in_band_mean"] > 0.8
