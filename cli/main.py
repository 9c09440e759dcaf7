"""``stereo2view`` console script: dispatch to the convert command or a subcommand.

``stereo2view INPUT [INPUT2] [flags]`` converts; ``stereo2view presets|eval|train ...`` run the
subcommands (a first positional argument that names a subcommand dispatches, anything else is an
input of the convert command). User errors (:class:`~stereo2view.errors.S2VError`, ``OSError``)
are one line on stderr, ``stereo2view: error: ...``, with exit status 1 (2 for bad usage, 130 for
Ctrl-C); any other exception is a bug and says so ("internal error ... rerun with --debug and
report it"); ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from .. import __version__
from ..errors import Cancelled, S2VError
from ..heap import retain_freed_memory

PROG = "stereo2view"

#: Subcommand name -> module exposing ``register(subparsers)``. Missing modules are skipped.
SUBCOMMANDS = {
    "presets": "stereo2view.cli.presets_cmd",
    "analyze": "stereo2view.cli.analyze_cmd",
    "join": "stereo2view.cli.join_cmd",
    "eval": "stereo2view.cli.eval_cmd",
    "train": "stereo2view.cli.train_cmd",
}
_GLOBAL_FLAGS = {"-q", "--quiet", "-v", "-vv", "-vvv", "--verbose", "--debug"}

EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 1, 2, 130


class UsageError(Exception):
    """Bad command line (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """``ArgumentParser`` whose errors are one line (no usage dump) and raise instead of exiting."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")


def error_line(message: str) -> None:
    sys.stderr.write(f"{PROG}: error: {message}\n")
    sys.stderr.flush()


def global_options() -> argparse.ArgumentParser:
    """Flags every command takes: -q, -v, --debug."""
    p = argparse.ArgumentParser(add_help=False)
    g = p.add_argument_group("general")
    g.add_argument("-q", "--quiet", action="store_true", help="no progress bar, only errors")
    g.add_argument("-v", "--verbose", action="count", default=0, help="log what happens (-vv: debug details)")
    g.add_argument("--debug", action="store_true", help="debug logging and full tracebacks on errors")
    return p


class _TqdmHandler(logging.Handler):
    """Log lines through ``tqdm.write`` so they do not break a progress bar."""

    def emit(self, record: logging.LogRecord) -> None:
        try:
            from tqdm import tqdm

            tqdm.write(self.format(record), file=sys.stderr)
        except Exception:  # pragma: no cover - logging must never raise
            self.handleError(record)


class _Formatter(logging.Formatter):
    def __init__(self, debug: bool):
        super().__init__()
        self.debug = debug

    def format(self, record: logging.LogRecord) -> str:
        msg = record.getMessage()
        if self.debug:
            return f"{PROG}: {record.levelname.lower()}: {record.name}: {msg}"
        if record.levelno >= logging.WARNING:
            return f"{PROG}: {record.levelname.lower()}: {msg}"
        return f"{PROG}: {msg}"


def setup_logging(quiet: bool = False, verbose: int = 0, debug: bool = False) -> None:
    level = logging.WARNING
    if verbose == 1:
        level = logging.INFO
    elif verbose >= 2 or debug:
        level = logging.DEBUG
    if quiet and not (verbose or debug):
        level = logging.ERROR
    root = logging.getLogger("stereo2view")
    for h in list(root.handlers):
        if isinstance(h, _TqdmHandler):
            root.removeHandler(h)
    handler = _TqdmHandler()
    handler.setFormatter(_Formatter(debug))
    root.addHandler(handler)
    root.setLevel(level)


def _first_command(argv: Sequence[str]) -> str | None:
    """The first argument after leading global flags, if it names a subcommand."""
    for arg in argv:
        if arg in _GLOBAL_FLAGS:
            continue
        return arg if arg in SUBCOMMANDS else None
    return None


def _subcommand_parser(name: str) -> argparse.ArgumentParser:
    parser = Parser(prog=PROG, parents=[global_options()])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    try:
        module = importlib.import_module(SUBCOMMANDS[name])
    except ImportError as e:
        if getattr(e, "name", None) == SUBCOMMANDS[name]:
            raise S2VError(f"the '{name}' command is not available in this installation") from None
        raise
    module.register(sub)
    return parser


def _dispatch(argv: list[str]) -> int:
    command = _first_command(argv)
    if command is not None:
        parser = _subcommand_parser(command)
        args = parser.parse_args(argv)
        setup_logging(args.quiet, args.verbose, args.debug)
        func = getattr(args, "func", None)
        if func is None:
            raise UsageError(f"the '{command}' command did not set a handler")
        return int(func(args) or 0)
    from . import convert

    return convert.main(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    retain_freed_memory()  # this process is the CLI's: frames reuse freed memory (stereo2view.heap)
    try:
        return _dispatch(argv)
    except UsageError as e:
        error_line(str(e))
        return EXIT_USAGE
    except (KeyboardInterrupt, Cancelled) as e:
        if debug:
            raise
        msg = str(e) if isinstance(e, Cancelled) else "interrupted; unfinished outputs removed"
        error_line(msg)
        return EXIT_INTERRUPTED
    except (S2VError, OSError) as e:  # the user's to fix: one line
        if debug:
            raise
        text = " ".join(str(e).split()) or type(e).__name__
        if isinstance(e, OSError) and e.filename:
            text = f"{e.filename}: {e.strerror or text}"
        error_line(text)
        return EXIT_ERROR
    except SystemExit:
        raise
    except Exception as e:  # anything else is a bug (ValueError/TypeError included)
        if debug:
            raise
        error_line(
            f"internal error ({type(e).__name__}: {' '.join(str(e).split())}); "
            "rerun with --debug and report it"
        )
        return EXIT_ERROR


def version_string() -> str:
    return f"{PROG} {__version__}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
