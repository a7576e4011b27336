"""The installed layout: one import name, every subpackage listed, no path manipulation."""

from __future__ import annotations

import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("app", "nav", "flightmodel", "assets")


def test_every_subpackage_is_installed():
    """A package folder missing from pyproject's list would be absent from a wheel."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {"flightnav"} | {
        "flightnav." + ".".join(p.parent.relative_to(ROOT).parts)
        for top in FOLDERS for p in (ROOT / top).rglob("__init__.py")
    }
    assert found == listed


def test_no_sys_path_manipulation():
    out = subprocess.run(["git", "grep", "-n", "sys.path", "--", *FOLDERS, "__init__.py", "bench", "tests"],
                         cwd=ROOT, capture_output=True, text=True)
    hits = [ln for ln in out.stdout.splitlines() if not ln.startswith("tests/test_packaging.py")]
    assert out.returncode in (0, 1) and hits == []


def test_the_import_name_is_flightnav_alone():
    """``app``, ``nav``... are not importable on their own (away from the source folder)."""
    code = ("import importlib.util, flightnav.app.cli, flightnav.nav.sins;"
            "print([m for m in ('app', 'nav', 'flightmodel', 'assets') if importlib.util.find_spec(m)])")
    p = subprocess.run([sys.executable, "-c", code], cwd="/", capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == "[]"
