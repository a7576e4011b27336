"""docs/cli.md documents every subcommand and every option of the real parser (app.cli)."""

import argparse
import re
from pathlib import Path

import pytest

from flightnav.app.cli import build_parser

DOC = Path(__file__).resolve().parents[1] / "docs" / "cli.md"


def _sections() -> dict[str, str]:
    """``{command: text}`` for each ``## `flightnav CMD ...``` heading (``""``: the top level,
    ``## `flightnav --version```)."""
    out: dict[str, str] = {}
    parts = re.split(r"^## `flightnav", DOC.read_text(encoding="utf-8"), flags=re.M)
    for part in parts[1:]:
        first = part.split(maxsplit=1)[0].rstrip("`")
        out["" if first.startswith("-") else first] = "## `flightnav" + part
    return out


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(subs) == 1
    return dict(subs[0].choices)


def _mentions(text: str, word: str) -> bool:
    return re.search(rf"(?<![\w-]){re.escape(word)}(?![\w-])", text) is not None


def test_every_subcommand_is_documented_and_nothing_else():
    assert set(_sections()) - {""} == set(_subcommands())


@pytest.mark.parametrize("command", sorted(_subcommands()))
def test_every_option_is_documented_under_its_subcommand(command):
    text = _sections()[command]
    missing = []
    for action in _subcommands()[command]._actions:
        if isinstance(action, argparse._HelpAction):
            continue
        if action.option_strings:
            missing += [o for o in action.option_strings if not _mentions(text, o)]
        elif not _mentions(text, action.dest.upper()):  # positionals: SCENARIO, FILE, FLIGHT
            missing.append(action.dest.upper())
        for choice in action.choices or ():
            if not _mentions(text, str(choice)):
                missing.append(f"{action.option_strings[0]} {choice}")
        default = action.default
        if default not in (None, False, [], argparse.SUPPRESS) and not _mentions(text, str(default)):
            missing.append(f"the default of {action.option_strings[0]} ({default})")
    assert not missing, f"docs/cli.md, flightnav {command}: not documented: {', '.join(missing)}"


def test_top_level_options_are_documented():
    text = _sections()[""]
    for action in build_parser()._actions:
        if action.option_strings and not isinstance(action, (argparse._HelpAction, argparse._SubParsersAction)):
            assert all(_mentions(text, o) for o in action.option_strings), action.option_strings


def test_no_stale_notes():
    text = DOC.read_text(encoding="utf-8")
    for stale in ("next issue", "later issue", "(pure SINS)"):
        assert stale not in text, stale
    assert "(pure SINS)" not in build_parser().format_help()
