"""Text helpers shared by the app's messages (every error and attribute that promises one line)."""

from __future__ import annotations

__all__ = ["one_line"]


def one_line(text: object) -> str:
    """``text`` as a single line: every run of whitespace (newlines included) becomes one space.

    >>> one_line("cannot open\\n  the file ")
    'cannot open the file'
    """
    return " ".join(str(text).split())
