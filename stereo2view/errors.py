"""Errors by kind.

* :class:`S2VError` and its subclasses are user-facing: bad input files, impossible settings,
  unwritable outputs. They are raised at the config and I/O boundary and the CLI prints them as
  one line (``stereo2view: error: ...``, exit status 1). ``S2VError`` is deliberately *not* a
  ``ValueError``, so that a bug deep in numpy is never mistaken for a user's mistake.
* ``ValueError`` / ``TypeError`` mean the library's API was called against its contract (wrong
  shapes, dtypes, arguments), scikit-image style. The CLI reports them, like any other exception,
  as an internal error and asks for a ``--debug`` rerun and a report.
"""

__all__ = ["S2VError", "InputError", "RangeError", "OutputError", "Cancelled"]


class S2VError(Exception):
    """A user-facing error: bad input, impossible settings, unwritable output."""


class InputError(S2VError):
    """An input file or folder cannot be read or does not form stereo frames."""


class RangeError(S2VError):
    """A disparity search range is invalid or does not fit the image."""


class OutputError(S2VError):
    """An output path cannot be written."""


class Cancelled(S2VError):
    """The run was stopped (Ctrl-C / stop event); unfinished outputs were removed."""
