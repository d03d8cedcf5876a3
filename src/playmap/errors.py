"""Exceptions that the command line maps to exit codes (bad input: 2, anything else: 1), and
the note (a warning) that it prints as one line."""

from __future__ import annotations


class PlaymapError(Exception):
    """Base class of playmap's own errors (CLI exit code 1)."""


class PlaymapNote(UserWarning):
    """Something the user should know that is not an error (an explicit value replacing a
    file's); the command line prints it as one ``playmap: ...`` line on stderr."""


class InputError(PlaymapError, ValueError):
    """Bad user input: a config key, a CLI option, a session file or row (CLI exit code 2).

    Also a :class:`ValueError`, so that ``except ValueError`` catches it in Python code.

    Parameters
    ----------
    source
        What was wrong: a dotted config key (``gesture.beta``), an option (``--set``), or a
        file path.
    rule
        The rule that was broken, in words (``must be 0 < beta < 0.5``).
    location
        Optional finer position: a row (``row 3``), a column, a line.
    """

    def __init__(self, source: str, rule: str, location: str | None = None) -> None:
        self.source = str(source)
        self.rule = rule
        self.location = location
        where = self.source if location is None else f"{self.source} ({location})"
        super().__init__(f"{where}: {rule}")

    def __reduce__(self):
        # Rebuilt from its fields, so that it survives pickling: a Dask worker sends it back
        # to the driver, which prints it as one line (the default would call __init__ with
        # the message alone and fail).
        return (type(self), (self.source, self.rule, self.location))
