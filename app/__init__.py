"""The ``flightnav`` command and everything around it: flight loop, live app, replays, flight
files, reports, the Rerun viewer (docs/cli.md)."""

import os as _os

if _os.environ.get("FLIGHTNAV_COMPILE_NOTE"):  # a worker process of a command: the first-run note
    from .compilenote import arm_from_environment as _arm

    _arm()
