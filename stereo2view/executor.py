"""``--executor ray``: the segments of one conversion computed by Ray workers.

The driver (this process) decides once what every worker must agree on (the search range, the
convergence and view positions, the output plan: :func:`stereo2view.pipeline.prepare`), then
hands the segments of ``segment_frames`` frames to a pool of Ray actors. Each actor loads the
disparity model once and computes one segment per call with :func:`stereo2view.pipeline.run`
(``segments=(k, k + 1)``, ``settled``: nothing is sampled again): the same code, warm-up and
atomic writes as a ``--segment K/N`` job, so the result equals a single-process run. A segment
whose worker fails or is lost (killed, out of memory, node gone) is given to a fresh actor, up to
:data:`ATTEMPTS` times; its partial files only ever had temporary names and a complete segment is
never written twice (workers skip what is already recorded). When every segment is there the
driver joins the outputs (:func:`stereo2view.io.segments.join_output`).

Inputs and outputs must be on storage every worker sees under the same path (one machine, NFS,
a cluster file system); docs/usage.md describes a cluster set-up. Ray is an optional dependency
(``pip install 'stereo2view[ray]'``).
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from collections.abc import Callable
from threading import Event
from typing import Any

from ._text import plural
from .config import PipelineConfig
from .errors import Cancelled, S2VError
from .io.segments import FOLDER_MANIFEST, join_output, parts_dir, segment_count
from .pipeline import RunResult, Settled, prepare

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
    """One Ray actor: the model loaded once, then one segment per :meth:`segment` call."""

    def __init__(self, cfg: PipelineConfig, settled: Settled) -> None:
        from .pipeline import _backend

        self.cfg, self.settled = cfg, settled
        self.backend = _backend(cfg)

    def pid(self) -> int:
        import os

        return os.getpid()

    def segment(self, k: int) -> tuple[int, int, dict[str, float]]:
        """Compute segment ``k``; returns ``(k, frames written, seconds per stage)``."""
        from .pipeline import run

        r = run(self.cfg, segments=(k, k + 1), backend=self.backend, settled=self.settled)
        return k, r.frames - r.kept, r.seconds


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
) -> RunResult:
    """Convert with ``cfg`` on Ray (module docstring). ``address``: a running cluster (``auto``,
    ``ray://host:10001``); ``None`` starts a local instance with ``workers`` CPUs (default 2) and
    stops it after. ``workers``: actors (default: the cluster's CPUs divided by the threads each
    uses). ``progress(frames done, total)`` is called as segments complete; ``stop`` stops after
    the segments in flight are abandoned (complete ones stay, ``--resume`` continues)."""
    ray = _import_ray()
    t0 = time.perf_counter()
    settled, info, plan = prepare(cfg)
    total, seg = info.frame_count, cfg.resume.segment_frames
    if total is None:
        raise S2VError("--executor ray needs a known frame count; give --frames")
    threads = cfg.runtime.threads or 1
    cfg = dataclasses.replace(
        cfg, runtime=dataclasses.replace(cfg.runtime, threads=threads, executor="local")
    )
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
            "ray: %s of %d thread(s), %s of %d frames (start-up %.1fs)",
            plural(n_workers, "worker"),
            threads,
            plural(segment_count(total, seg), "segment"),
            seg,
            t_up,
        )
        seconds = _schedule(ray, cfg, settled, total, seg, n_workers, threads, progress, stop)
        for path in _joinable(plan):
            join_output(path)
    finally:
        if started:
            ray.shutdown()
    seconds["wall"] = time.perf_counter() - t0
    seconds["ray_startup"] = t_up
    positions = settled.views[0] if settled.views is not None else ()
    return RunResult(plan.paths, total, seconds, settled.range, cfg.disparity.model, positions)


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
) -> dict[str, float]:
    """Every segment through a pool of ``n_workers`` actors, one in flight per actor; a lost
    actor is replaced and its segment retried. Returns the workers' seconds per stage, summed."""
    actor_cls = ray.remote(num_cpus=threads, max_restarts=0)(_Worker)
    todo = list(range(segment_count(total, seg)))
    tries = dict.fromkeys(todo, 0)
    idle = [actor_cls.remote(cfg, settled) for _ in range(n_workers)]
    running: dict[Any, tuple[int, Any]] = {}  # task ref -> (segment, actor)
    seconds: dict[str, float] = {}
    done_frames = 0
    if progress is not None:
        progress(0, total)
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
                running[actor.segment.remote(k)] = (k, actor)
            ready, _ = ray.wait(list(running), num_returns=1, timeout=0.5)
            for ref in ready:
                k, actor = running.pop(ref)
                try:
                    _, frames, secs = ray.get(ref)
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
                for name, v in secs.items():
                    seconds[name] = seconds.get(name, 0.0) + v
                done_frames += min(seg, total - k * seg)
                log.debug("segment %d done (%d frames written)", k, frames)
                if progress is not None:
                    progress(done_frames, total)
    finally:
        for _, actor in running.values():
            ray.kill(actor)
    return seconds
