"""Data files shipped with flightnav: scenarios, sensor presets, meshes.

The files live inside this package so that they are found the same way from a source
checkout, an editable install (``pip install -e .``) and a regular install
(``pip install .``; ``pyproject.toml`` lists them as package data). Use :func:`path`
rather than building paths from ``__file__`` elsewhere::

    from flightnav.assets import path
    path("scenarios", "paper.toml")

Layout: ``scenarios/*.toml`` (flight scenarios, see ``docs/scenarios.md``),
``sensors/*.toml`` (sensor presets), ``meshes/*`` (3-D models for the viewer).
"""
from __future__ import annotations

import pathlib
from importlib.resources import files

__all__ = ["path"]


def path(*parts: str) -> pathlib.Path:
    """File system path of a file (or folder) inside the ``assets`` package.

    ``path()`` is the package folder itself, ``path("scenarios", "level.toml")`` a file in
    it. The path is returned whether or not the file exists (test with ``.exists()``).

    Raises ``ValueError`` for a part that is absolute or climbs out of the package
    (``".."``), and ``RuntimeError`` if the package is not on the file system (e.g. run
    from a zip archive), which flightnav does not support.
    """
    root = files(__name__)
    if not isinstance(root, pathlib.Path):
        raise RuntimeError(f"the assets package is not on the file system ({root!r})")
    result = root
    for part in parts:
        part_path = pathlib.PurePath(part)
        if part_path.is_absolute() or ".." in part_path.parts:
            raise ValueError(f"assets.path: {part!r} must be a relative path inside the package")
        result = result / part_path
    return result
