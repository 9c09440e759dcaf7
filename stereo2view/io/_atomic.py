"""Write-to-temp-then-rename helpers shared by the writers (private)."""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path

from stereo2view.errors import OutputError

log = logging.getLogger(__name__)


def temp_path(final: Path) -> Path:
    """A hidden sibling of ``final`` that keeps its extension: ``dir/.name.<pid>.part.ext``.

    The extension stays last so format choice by extension (OIIO, FFmpeg muxers) still works; the
    leading dot keeps it out of :func:`stereo2view.io.frames.find_frames` listings.
    """
    return final.with_name(f".{final.stem}.{os.getpid()}.part{final.suffix}")


def prepare_parent(final: Path) -> None:
    """Create the parent folder of ``final``; ``OutputError`` when impossible or ``final`` is a folder."""
    if final.is_dir():
        raise OutputError(f"cannot write {final}: it is a folder")
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"cannot create the output folder {final.parent}: {e.strerror or e}") from e


def discard(tmp: Path) -> None:
    """Remove a temporary file if it exists, ignoring errors."""
    with contextlib.suppress(OSError):
        tmp.unlink()


def commit(tmp: Path, final: Path) -> None:
    """``os.replace`` ``tmp`` onto ``final`` (atomic on one file system); ``OutputError`` on failure.

    ``tmp``'s data is flushed to disk first, so after a power loss ``final`` is either the old file
    or the complete new one (never a renamed, still empty file)."""
    with contextlib.suppress(OSError):
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    try:
        os.replace(tmp, final)
    except OSError as e:
        discard(tmp)
        raise OutputError(f"cannot write {final}: {e.strerror or e}") from e


@contextlib.contextmanager
def atomic_target(final: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; rename it to ``final`` if the block succeeds.

    On any exception (``KeyboardInterrupt`` included) the temporary file is removed and an existing
    ``final`` is left untouched.
    """
    final = Path(final)
    prepare_parent(final)
    tmp = temp_path(final)
    try:
        yield tmp
    except BaseException:
        discard(tmp)
        raise
    if not tmp.exists():
        raise OutputError(f"writing {final} produced no file")
    commit(tmp, final)


def write_bytes(final: str | os.PathLike[str], data: bytes | memoryview) -> None:
    """Write ``data`` to ``final`` atomically (:func:`atomic_target`); ``OutputError`` on failure."""
    with atomic_target(final) as tmp:
        try:
            tmp.write_bytes(data)
        except OSError as e:
            raise OutputError(f"cannot write {final}: {e.strerror or e}") from e
