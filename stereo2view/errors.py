"""Errors the CLI reports as one clear line (no traceback unless --debug)."""


class S2VError(ValueError):
    """A user-facing error: bad input, impossible settings, unwritable output."""


class InputError(S2VError):
    """An input file or folder cannot be read or does not form stereo frames."""


class OutputError(S2VError):
    """An output path cannot be written."""


class Cancelled(S2VError):
    """The run was stopped (Ctrl-C / stop event); unfinished outputs were removed."""
