"""``--ray-transfer object-store``: a segment's input files go to its Ray worker and its output
files come back to the driver, for workers that do not see the driver's storage.

Driver side: :class:`InputFiles` names the files a segment reads (a video: the whole file, put
into the object store once and shared by every segment; a frame folder: the frames of the segment,
its temporal warm-up and the first frame of the selection, read when the segment is handed out)
and :class:`Landing` opens the real outputs as a shared-storage worker does (the manifests with
the settings hash, the complete segments of a resumed run, a refusal when the settings differ),
then writes each file a worker returns atomically into its final place; a video segment's
sidecar, which records it, goes last. Worker side: :func:`scratch` is a private folder for one
segment (removed after, on failure too; :func:`sweep_scratch` removes those of killed workers),
:func:`materialise` writes the input there, :func:`relocated` is the config that reads from it
and writes the outputs into it under their own names and relative layout (:class:`Relocation`)
and :func:`collect` reads back what the segment wrote.

Convention of the messages: an input entry is ``(input index, path inside the input ("" for
the input file itself), data)``, data being the ``put`` handle of the file's bytes as a ``uint8``
array or ``None`` for an empty placeholder (a frame of the folder this segment does not read:
the listing, hence frame names and numbers, stays the input's). An output file is ``(output
index, where, name, bytes)``: the index into :attr:`~stereo2view.outputs.OutputPlan.paths`,
``where`` one of ``parts`` (``<output>.parts/<name>``), ``dir`` (``<output>/<name>``) or
``file`` (the output itself).

Memory: the files a segment wrote travel as one result, so they pass through the driver's memory
at once (bounded by what one segment writes: its video part, frame, EXR and preview files).
Ray itself stays in :mod:`stereo2view.executor`: the functions here take ``put``/``get``.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ._text import plural
from .config import PipelineConfig
from .errors import InputError, S2VError
from .io._atomic import write_bytes
from .io.frames import find_frames
from .io.segments import MANIFEST, parts_dir
from .io.source import SourceInfo
from .outputs import OutputPlan, Sink, is_file_name
from .sinks import VideoSink, open_sinks, settings_hash

log = logging.getLogger(__name__)

__all__ = [
    "InputFiles",
    "Landing",
    "Relocation",
    "relocated",
    "materialise",
    "collect",
    "scratch",
    "sweep_scratch",
    "SCRATCH_PREFIX",
]

InputEntry = tuple[int, str, Any]
OutputFile = tuple[int, str, str, bytes]

#: Worker scratch folders: ``<tmp>/s2v-ray-<host>-<pid>-<random>``.
SCRATCH_PREFIX = "s2v-ray-"


def _name(path: Path, what: str) -> str:
    """The last component of ``path`` as given (``.``/``..`` resolved, symlinks not)."""
    name = Path(os.path.abspath(path)).name
    if not name:
        raise S2VError(f"--ray-transfer object-store: {what} {path} has no name; give a folder below /")
    return name


@dataclass(frozen=True)
class Relocation:
    """Where a worker puts a segment's input and outputs under its scratch folder ``root``:
    input ``i`` at ``root/in/<i>/<its name>``; ``-o`` at ``root/out/<its name>`` (without ``-o``
    the outputs go beside the relocated input, as the real ones go beside the real input), so
    every output keeps its name and its place relative to the others."""

    inputs: tuple[str, ...]
    output: str | None
    output_is_folder: bool

    @classmethod
    def of(cls, cfg: PipelineConfig) -> Relocation:
        out = cfg.output.path
        return cls(
            tuple(_name(p, "the input") for p in cfg.input.paths),
            None if out is None else _name(out, "-o"),
            out is not None and not is_file_name(out, cfg.output.path_is_folder),
        )

    def input_path(self, root: Path, i: int) -> Path:
        return root / "in" / str(i) / self.inputs[i]


def relocated(cfg: PipelineConfig, root: Path, where: Relocation) -> PipelineConfig:
    """``cfg`` reading its input from, and writing its outputs into, the scratch folder ``root``
    (:class:`Relocation`); nothing to resume there."""
    out = None if where.output is None else root / "out" / where.output
    return replace(
        cfg,
        input=replace(cfg.input, paths=tuple(where.input_path(root, i) for i in range(len(where.inputs)))),
        output=replace(cfg.output, path=out, path_is_folder=where.output_is_folder),
        resume=replace(cfg.resume, resume=False),
    )


def _file_data(path: Path) -> np.ndarray:
    """The bytes of ``path`` as a ``uint8`` array, memory-mapped (the object store copies them
    without a copy in this process's memory)."""
    try:
        if path.stat().st_size == 0:
            return np.zeros(0, np.uint8)
        return np.memmap(path, np.uint8, mode="r")
    except OSError as e:
        raise InputError(f"cannot read {path}: {e.strerror or e}") from None


class InputFiles:
    """Driver side: the input entries (module docstring) of each segment. A video, two videos or
    images: every file, put once here and shared by all segments. A frame folder: the listing,
    with data only for the frames a segment reads, put when it is handed out."""

    def __init__(self, cfg: PipelineConfig, put: Callable[[np.ndarray], Any]) -> None:
        self.put = put
        self.start, self.step = cfg.input.start, cfg.input.step
        first = Path(cfg.input.paths[0])
        self.folder: Path | None = first if len(cfg.input.paths) == 1 and first.is_dir() else None
        self.listing: list[tuple[str, ...]] = []  # a folder's files per source frame, relative
        self.files: list[InputEntry] = []
        if self.folder is not None:
            for item in find_frames(self.folder).items:
                paths = item if isinstance(item, tuple) else (item,)
                self.listing.append(tuple(Path(p).relative_to(self.folder).as_posix() for p in paths))
        else:
            self.files = [(i, "", put(_file_data(Path(p)))) for i, p in enumerate(cfg.input.paths)]

    def entries(self, positions: Sequence[int]) -> list[InputEntry]:
        """What a segment reading selection ``positions`` gets (a frame folder: those frames and
        the first of the selection, which opening the input reads; the rest as placeholders)."""
        if self.folder is None:
            return self.files
        need = {self.start + p * self.step for p in (0, *positions)}
        return [
            (0, rel, self.put(_file_data(self.folder / rel)) if frame in need else None)
            for frame, rels in enumerate(self.listing)
            for rel in rels
        ]


def materialise(
    root: Path, where: Relocation, entries: Sequence[InputEntry], get: Callable[[Any], np.ndarray]
) -> None:
    """Worker side: write the input ``entries`` under the scratch folder ``root``."""
    for i, rel, data in entries:
        path = where.input_path(root, i) / rel if rel else where.input_path(root, i)
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as f:
            if data is not None:
                f.write(get(data).data)


def collect(outputs: Sequence[Path]) -> list[OutputFile]:
    """Worker side: the files a segment wrote for ``outputs`` (its run's
    :attr:`~stereo2view.pipeline.RunResult.outputs`, the plan's paths in order): a video's parts
    (segment file and sidecar, not the manifest), the frames of a sequence, EXR or preview
    folder, a single image. Hidden files (temporary names, folder manifests) are not outputs."""
    files: list[OutputFile] = []
    seen: set[Path] = set()
    for i, path in enumerate(outputs):
        if parts_dir(path).is_dir():
            where, folder = "parts", parts_dir(path)
        elif path.is_dir():
            where, folder = "dir", path
        else:
            if path.is_file() and path not in seen:
                seen.add(path)
                files.append((i, "file", "", path.read_bytes()))
            continue
        for f in sorted(folder.iterdir()):
            if f in seen or not f.is_file() or f.name.startswith("."):
                continue
            if where == "parts" and f.name == MANIFEST:
                continue
            seen.add(f)
            files.append((i, where, f.name, f.read_bytes()))
    return files


class Landing:
    """Driver side: the real outputs, opened in ``stack`` as a shared-storage worker opens them
    (:func:`stereo2view.sinks.open_sinks` with ``shared``: manifests holding the settings hash,
    complete segments of an earlier run with the same settings kept), and the files workers
    return written into them."""

    def __init__(
        self, stack: contextlib.ExitStack, cfg: PipelineConfig, info: SourceInfo, plan: OutputPlan
    ) -> None:
        n_views = len(cfg.views.positions) if plan.streams else 0
        self.paths = plan.paths
        self.sinks: list[Sink] = open_sinks(
            stack, plan, cfg, info, settings_hash(cfg, info), n_views, shared=True
        )
        assert len(self.sinks) == len(self.paths)  # one sink per planned path, in order
        self.seg, self.total = cfg.resume.segment_frames, info.frame_count or 0

    def complete(self, k: int) -> bool:
        """Whether segment ``k`` is there already (every output has its every frame)."""
        frames = range(k * self.seg, min((k + 1) * self.seg, self.total))
        return bool(self.sinks) and all(s.done(p) for s in self.sinks for p in frames)

    def land(self, k: int, names: Sequence[str], files: Sequence[OutputFile]) -> None:
        """Write segment ``k``'s ``files`` (a worker's :func:`collect`; its outputs were
        ``names``), each atomically; the video segments are recorded last, as their writer does."""
        if list(names) != [p.name for p in self.paths]:
            raise S2VError(
                f"segment {k}: the worker planned the outputs {list(names)}, this process "
                f"{[p.name for p in self.paths]}; use --ray-transfer shared"
            )
        records: list[tuple[int, dict[str, Any]]] = []
        for i, where, name, data in files:
            path = self.paths[i]
            if where == "parts" and name.endswith(".json"):  # a sidecar: the segment's record
                records.append((i, json.loads(data)))
            else:
                write_bytes(_target(path, where, name), data)
        for i, seg in records:
            sink = self.sinks[i]
            assert isinstance(sink, VideoSink) and int(seg["index"]) == k
            sink.video.record(seg)
        log.debug("segment %d: %d files written", k, len(files))


def _target(path: Path, where: str, name: str) -> Path:
    """Where an output file (module docstring) of the output planned at ``path`` goes."""
    if where == "parts":
        return parts_dir(path) / name
    return path / name if where == "dir" else path


def _host() -> str:
    return socket.gethostname().replace("/", "_")


@contextlib.contextmanager
def scratch() -> Iterator[Path]:
    """A private folder for one segment, ``<tmp>/s2v-ray-<host>-<pid>-<random>``; removed after,
    whatever happens (a killed process leaves it to :func:`sweep_scratch`)."""
    root = Path(tempfile.mkdtemp(prefix=f"{SCRATCH_PREFIX}{_host()}-{os.getpid()}-"))
    try:
        yield root
    finally:
        shutil.rmtree(root, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's
        return True
    return True


def sweep_scratch() -> int:
    """Remove the scratch folders of this host's processes that are gone (a worker killed during
    a segment); returns how many. Called as a worker starts."""
    prefix = f"{SCRATCH_PREFIX}{_host()}-"
    gone = 0
    for d in Path(tempfile.gettempdir()).glob(f"{prefix}*"):
        pid = d.name[len(prefix) :].split("-")[0]
        if pid.isdigit() and not _alive(int(pid)):
            shutil.rmtree(d, ignore_errors=True)
            gone += 1
    if gone:
        log.info("removed %s of killed workers", plural(gone, "scratch folder"))
    return gone
