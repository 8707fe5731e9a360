"""One exception hierarchy for the whole toolkit.

Library code raises a subclass of :class:`CalibError` for anything a user can fix (a bad
file, a bad option, data that cannot support the requested fit). Only the command line
catches it, prints its one-line message and exits with code 2. Anything else escaping is
a bug in calib and is allowed to show its traceback.
"""

from __future__ import annotations


class CalibError(Exception):
    """Base class: a problem with the user's input or options (exit code 2)."""


class InputFileError(CalibError):
    """A file is missing, unreadable, or its content is malformed."""


class DataError(CalibError):
    """The data are well formed but cannot support the requested computation
    (too few cases, rank deficiency, saturation, ...)."""


class OptionError(CalibError):
    """A command-line option has an invalid value."""


class OutputError(CalibError):
    """An output cannot be written where the user asked (a file in the way, no permission)."""
