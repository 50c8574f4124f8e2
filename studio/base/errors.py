"""Exceptions raised at the studio's public boundary.

Every error a user can cause (a bad file, an impossible argument) is a
:class:`StudioError`, whose message is one line naming the problem; the CLI
prints it and exits with code 2.
"""

from __future__ import annotations


class StudioError(ValueError):
    """A problem with the user's input, described in one line."""

    def __init__(self, message: str) -> None:
        # One line, always: the CLI and the app show it verbatim.
        super().__init__(" ".join(str(message).split()))


class DataFileError(StudioError):
    """A data or input file is missing, malformed or of an unknown version."""


class CalibrationError(StudioError):
    """A feature-point set cannot be calibrated (e.g. a degenerate solve)."""
