"""Small helpers shared by the tests that run the ``flightnav`` command."""


def without_compile_note(stderr: str) -> str:
    """stderr without the first-run compile note (printed once on a cold numba cache, before
    any other line, so a fresh clone's first command that compiles prints it), stripped."""
    return "\n".join(ln for ln in stderr.splitlines() if not ln.startswith("flightnav: compiling")).strip()
