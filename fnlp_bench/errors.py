"""User-facing errors.

Every error a user can cause (bad files, bad names, invalid sequences) is raised as
:class:`UserError` with a one-line message that names the offending item and says how to
fix it.  The CLI turns it into exit code 2 and prints the message without a traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """A one-line, actionable error caused by user input (CLI exit code 2)."""

    def __init__(self, message: str) -> None:
        if "\n" in message:
            message = " ".join(message.split())
        super().__init__(message)
