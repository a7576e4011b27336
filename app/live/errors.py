"""The live app's one error: a live flight cannot start."""

__all__ = ["LiveError"]


class LiveError(Exception):
    """A live flight cannot start; the message is one line naming the problem and the fix."""
