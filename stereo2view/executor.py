"""``--executor ray``: the segments of one conversion computed by Ray workers.

The driver (this process) decides once what every worker must agree on (the search range, the
convergence and view positions, the output plan: :func:`stereo2view.pipeline.prepare`), then
hands the segments of ``segment_frames`` frames to a pool of Ray actors. Each actor loads the
disparity model once and computes one segment per call with :func:`stereo2view.pipeline.run`
(``segments=(k, k + 1)``, ``settled``: nothing is sampled again): the same code, warm-up and
atomic writes as a ``--segment K/N`` job, so the result equals a single-process run. A segment
whose worker fails or is lost (killed, out of memory, node gone) is given to a fresh actor, up to
:data:`ATTEMPTS` times; its partial files only ever had temporary names and a complete segment is
never written twice (complete ones are skipped). When every segment is there the driver joins the
outputs (:func:`stereo2view.io.segments.join_output`).

How workers reach the files (``--ray-transfer``):

* ``shared`` (default): input and outputs on storage every worker sees under the same path (one
  machine, NFS, a cluster file system); each worker reads the input and writes its segment's
  outputs itself (video parts, frame files, their records), skipping what is complete.
* ``object-store`` (:mod:`stereo2view.transfer`): workers need no shared storage. The driver
  puts the input into Ray's object store (a video file's bytes once for all segments; of a frame
  folder only the frames each segment reads); a worker writes it into a private scratch folder,
  runs the segment there with its outputs redirected into the same folder (same names and
  layout) and returns the files it wrote; the driver writes each one atomically into its real
  place and records the segment exactly as a shared-storage worker does, so ``--resume``,
  ``join`` and the guarantees above hold. The driver skips the segments already complete. A
  segment's output files pass through the driver's memory at once (bounded by what one segment
  writes: lower ``--segment-frames`` for big EXR exports); the scratch folder is removed after
  each segment, on failure too (a killed worker's by the next worker started on its host).

docs/usage.md describes a cluster set-up. Ray is an optional dependency
(``pip install 'stereo2view[ray]'``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import shutil
import time
from collections.abc import Callable
from threading import Event
from typing import Any, Protocol

from ._text import plural
from .config import PipelineConfig
from .errors import Cancelled, S2VError
from .io.segments import FOLDER_MANIFEST, join_output, parts_dir, segment_count
from .io.source import SourceInfo
from .outputs import OutputPlan
from .pipeline import RunResult, Settled, prepare, warmup_frames
from .transfer import InputFiles, Landing, Relocation

log = logging.getLogger(__name__)

__all__ = ["run_ray", "ATTEMPTS"]

#: Tries per segment before the run fails (a lost worker is retried; a user error is not).
ATTEMPTS = 3

ProgressFn = Callable[[int, "int | None"], None]


def _import_ray():
    try:
        import ray
    except ImportError:
        raise S2VError("--executor ray needs Ray: pip install 'stereo2view[ray]'") from None
    return ray


class _Worker:
    """One Ray actor: the model loaded once, then one segment per :meth:`segment` call (or
    :meth:`segment_via_store` with ``--ray-transfer object-store``)."""

    def __init__(self, cfg: PipelineConfig, settled: Settled) -> None:
        from .heap import retain_freed_memory
        from .pipeline import _backend

        retain_freed_memory()  # the actor's process is ours, as the CLI's is
        self.cfg, self.settled = cfg, settled
        self.backend = _backend(cfg)
        if cfg.runtime.ray_transfer == "object-store":
            from .transfer import sweep_scratch

            sweep_scratch()

    def pid(self) -> int:
        import os

        return os.getpid()

    def segment(self, k: int) -> tuple[int, int, dict[str, float], int]:
        """Compute segment ``k`` on the shared storage; returns ``(k, frames written, seconds per
        stage, frames repeated)`` (``--on-bad-frame repeat``)."""
        from .pipeline import run

        r = run(self.cfg, segments=(k, k + 1), backend=self.backend, settled=self.settled)
        return k, r.frames - r.kept, r.seconds, r.repeated

    def segment_via_store(self, k: int, inputs: list, where: Any) -> tuple:
        """Compute segment ``k`` in a scratch folder from the input ``inputs`` (object refs, see
        :mod:`stereo2view.transfer`); returns ``(k, frames written, seconds per stage, the
        outputs' names, the files written, frames repeated)``."""
        import ray

        from .pipeline import run
        from .transfer import collect, materialise, relocated, scratch

        with scratch() as root:
            t = time.perf_counter()
            materialise(root, where, inputs, ray.get)
            staged = time.perf_counter() - t
            cfg = relocated(self.cfg, root, where)
            r = run(cfg, segments=(k, k + 1), backend=self.backend, settled=self.settled)
            t = time.perf_counter()
            files = collect(r.outputs)
            seconds = {**r.seconds, "transfer": staged + time.perf_counter() - t}
            return k, r.frames - r.kept, seconds, [p.name for p in r.outputs], files, r.repeated


class _Transfer(Protocol):
    """How segments reach the workers and their outputs the real output paths."""

    def pending(self, count: int) -> list[int]:
        """The segments (of ``count``) to hand out."""
        ...

    def submit(self, actor: Any, k: int) -> Any:
        """Start segment ``k`` on ``actor``; its result's ref."""
        ...

    def finish(self, k: int, result: tuple) -> tuple[int, dict[str, float], int]:
        """Segment ``k``'s result in place: ``(frames written, seconds per stage, frames
        repeated)``."""
        ...


class _Shared:
    """``--ray-transfer shared``: workers read and write on the shared storage (and skip the
    segments complete there)."""

    def pending(self, count: int) -> list[int]:
        return list(range(count))

    def submit(self, actor: Any, k: int) -> Any:
        return actor.segment.remote(k)

    def finish(self, k: int, result: tuple) -> tuple[int, dict[str, float], int]:
        return result[1], result[2], result[3]


class _ObjectStore:
    """``--ray-transfer object-store`` (module docstring): the input through the object store,
    the outputs back to this process, written here (:class:`stereo2view.transfer.Landing`)."""

    def __init__(
        self,
        ray: Any,
        cfg: PipelineConfig,
        settled: Settled,
        info: SourceInfo,
        plan: OutputPlan,
        stack: contextlib.ExitStack,
    ) -> None:
        self.cfg, self.total = cfg, info.frame_count or 0
        self.where = Relocation.of(cfg)
        self.landing = Landing(stack, settled.apply(cfg), info, plan)
        self.inputs = InputFiles(cfg, ray.put)

    def pending(self, count: int) -> list[int]:
        return [k for k in range(count) if not self.landing.complete(k)]

    def submit(self, actor: Any, k: int) -> Any:
        seg = self.cfg.resume.segment_frames
        first = k * seg  # the segment and the frames before it that warm the temporal filter up
        reads = range(max(0, first - warmup_frames(self.cfg)), min(first + seg, self.total))
        return actor.segment_via_store.remote(k, self.inputs.entries(reads), self.where)

    def finish(self, k: int, result: tuple) -> tuple[int, dict[str, float], int]:
        _, frames, seconds, names, files, repeated = result
        t = time.perf_counter()
        self.landing.land(k, names, files)
        seconds = {**seconds, "transfer": seconds.get("transfer", 0.0) + time.perf_counter() - t}
        return frames, seconds, repeated


def _fresh_outputs(cfg: PipelineConfig, plan) -> None:
    """Without ``--resume``: drop what an earlier run left (parts, frame-folder manifests), as a
    single-process run does, before workers share the folders."""
    if cfg.resume.resume:
        return
    for s in plan.streams:
        if s.kind == "video":
            shutil.rmtree(parts_dir(s.path), ignore_errors=True)
        elif (s.path / FOLDER_MANIFEST).is_file():
            (s.path / FOLDER_MANIFEST).unlink()
    if plan.exr_dir is not None and (plan.exr_dir / FOLDER_MANIFEST).is_file():
        (plan.exr_dir / FOLDER_MANIFEST).unlink()


def _user_error(e: BaseException) -> BaseException | None:
    """The user-facing error a Ray task raised (the cause of its RayTaskError), else ``None``."""
    cause = getattr(e, "cause", None)
    return cause if isinstance(cause, S2VError) else None


def run_ray(
    cfg: PipelineConfig,
    progress: ProgressFn | None = None,
    stop: Event | None = None,
    *,
    address: str | None = None,
    workers: int | None = None,
    transfer: str | None = None,
) -> RunResult:
    """Convert with ``cfg`` on Ray (module docstring). ``address``: a running cluster (``auto``,
    ``ray://host:10001``); ``None`` starts a local instance with ``workers`` CPUs (default 2) and
    stops it after. ``workers``: actors (default: the cluster's CPUs divided by the threads each
    uses). ``transfer``: ``shared`` or ``object-store`` (default: ``cfg.runtime.ray_transfer``).
    ``progress(frames done, total)`` is called as segments complete; ``stop`` stops after
    the segments in flight are abandoned (complete ones stay, ``--resume`` continues)."""
    ray = _import_ray()
    t0 = time.perf_counter()
    settled, info, plan = prepare(cfg)
    total, seg = info.frame_count, cfg.resume.segment_frames
    if total is None:
        raise S2VError("--executor ray needs a known frame count; give --frames")
    threads = cfg.runtime.threads or 1
    runtime = dataclasses.replace(
        cfg.runtime, threads=threads, executor="local", ray_transfer=transfer or cfg.runtime.ray_transfer
    )
    cfg = dataclasses.replace(cfg, runtime=runtime)
    _fresh_outputs(cfg, plan)
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers or 2, include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
        started = True
    try:
        t_up = time.perf_counter() - t0
        cpus = int(ray.cluster_resources().get("CPU", 1))
        n_workers = max(1, min(workers or cpus // threads, segment_count(total, seg)))
        log.info(
            "ray: %s of %d thread(s), %s of %d frames, %s transfer (start-up %.1fs)",
            plural(n_workers, "worker"),
            threads,
            plural(segment_count(total, seg), "segment"),
            seg,
            runtime.ray_transfer,
            t_up,
        )
        with contextlib.ExitStack() as stack:
            mode: _Transfer = (
                _ObjectStore(ray, cfg, settled, info, plan, stack)
                if runtime.ray_transfer == "object-store"
                else _Shared()
            )
            seconds, repeated = _schedule(
                ray, cfg, settled, total, seg, n_workers, threads, progress, stop, mode
            )
        for path in _joinable(plan):
            join_output(path)
    finally:
        if started:
            ray.shutdown()
    seconds["wall"] = time.perf_counter() - t0
    seconds["ray_startup"] = t_up
    positions = settled.views[0] if settled.views is not None else ()
    return RunResult(
        plan.paths, total, seconds, settled.range, cfg.disparity.model, positions, repeated=repeated
    )


def _joinable(plan) -> list:
    paths = [s.path for s in plan.streams if s.kind in ("video", "sequence")]
    return paths + ([plan.exr_dir] if plan.exr_dir is not None else [])


def _schedule(
    ray: Any,
    cfg: PipelineConfig,
    settled: Settled,
    total: int,
    seg: int,
    n_workers: int,
    threads: int,
    progress: ProgressFn | None,
    stop: Event | None,
    mode: _Transfer,
) -> tuple[dict[str, float], int]:
    """Every pending segment through a pool of ``n_workers`` actors, one in flight per actor; a
    lost actor is replaced and its segment retried. Returns the workers' seconds per stage
    (and the transfer's), summed, and the frames they repeated (``--on-bad-frame repeat``)."""
    actor_cls = ray.remote(num_cpus=threads, max_restarts=0)(_Worker)
    count = segment_count(total, seg)
    todo = mode.pending(count)
    tries = dict.fromkeys(todo, 0)
    idle = [actor_cls.remote(cfg, settled) for _ in range(min(n_workers, len(todo)))]
    running: dict[Any, tuple[int, Any]] = {}  # task ref -> (segment, actor)
    seconds: dict[str, float] = {}
    repeated = 0
    done_frames = sum(min(seg, total - k * seg) for k in set(range(count)) - set(todo))
    if progress is not None:
        progress(done_frames, total)
    try:
        while todo or running:
            if stop is not None and stop.is_set():
                raise Cancelled(
                    f"interrupted after {plural(done_frames, 'frame')}; complete segments kept "
                    "(rerun with --resume to continue)"
                )
            while todo and idle:
                k, actor = todo.pop(0), idle.pop()
                tries[k] += 1
                running[mode.submit(actor, k)] = (k, actor)
            ready, _ = ray.wait(list(running), num_returns=1, timeout=0.5)
            for ref in ready:
                k, actor = running.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    err = _user_error(e)
                    if err is not None:
                        raise err from None
                    raise
                except (ray.exceptions.RayActorError, ray.exceptions.WorkerCrashedError) as e:
                    log.warning("segment %d: worker lost (%s); it is computed again", k, type(e).__name__)
                    if tries[k] >= ATTEMPTS:
                        raise S2VError(
                            f"segment {k}: its worker was lost {ATTEMPTS} times; giving up"
                        ) from None
                    todo.insert(0, k)
                    idle.append(actor_cls.remote(cfg, settled))  # a fresh actor (the lost one cannot restart)
                    continue
                idle.append(actor)
                frames, secs, reps = mode.finish(k, result)
                repeated += reps
                for name, v in secs.items():
                    seconds[name] = seconds.get(name, 0.0) + v
                done_frames += min(seg, total - k * seg)
                log.debug("segment %d done (%d frames written)", k, frames)
                if progress is not None:
                    progress(done_frames, total)
    finally:
        for _, actor in running.values():
            ray.kill(actor)
    return seconds, repeated
