"""The notebook API (``import flightnav``, docs/api.md): its example runs as written, and importing it is cheap."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
API_MD = ROOT / "docs" / "api.md"


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python\n(.*?)^```", text, flags=re.S | re.M)


def test_the_docs_example_runs(tmp_path):
    """Every python block of docs/api.md, in order, in one fresh interpreter, in an empty folder."""
    blocks = _python_blocks(API_MD.read_text(encoding="utf-8"))
    assert len(blocks) >= 2
    script = tmp_path / "api_example.py"
    script.write_text("\n".join(blocks), encoding="utf-8")
    p = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "SINS/BDII horizontal error RMS" in p.stdout and "east_m" in p.stdout
    assert (tmp_path / "paper-2min.h5").is_file()
    assert "Traceback" not in p.stderr


def test_the_docs_name_every_function():
    import flightnav

    text = API_MD.read_text(encoding="utf-8")
    for name in flightnav.__all__:
        assert f"flightnav.{name}(" in text, name
        assert callable(getattr(flightnav, name)) and getattr(flightnav, name).__doc__, name


def test_import_flightnav_is_light():
    """``import flightnav`` imports none of JSBSim, numba, h5py, rerun (nor matplotlib, pygame)."""
    heavy = ("jsbsim", "numba", "h5py", "rerun", "matplotlib", "pygame")
    code = (f"import sys, flightnav; heavy = {heavy!r}; "
            "print(','.join(m for m in heavy if m in sys.modules))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd="/")
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "", f"imported by 'import flightnav': {p.stdout.strip()}"


def test_bad_input_is_a_one_line_error(tmp_path):
    import pytest

    import flightnav
    from flightnav.app.replay import ReplayError
    from flightnav.app.scenario import ScenarioError

    with pytest.raises(ScenarioError) as e:
        flightnav.fly_scenario("no-such-scenario", tmp_path / "x.h5")
    assert "\n" not in str(e.value)
    with pytest.raises(ScenarioError):
        flightnav.fly_scenario("level", tmp_path / "x.h5", duration_s=-3)
    (tmp_path / "there.h5").write_text("a file")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        flightnav.fly_scenario("level", tmp_path / "there.h5", duration_s=1)
    with pytest.raises(ReplayError) as e:
        flightnav.replay(tmp_path / "missing.h5")
    assert "missing.h5" in str(e.value) and "\n" not in str(e.value)
