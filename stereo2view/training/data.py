"""On-the-fly batches of procedural stereo scenes, deterministic by (seed, step)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch

from .scenes import (
    PhotometricConfig,
    SceneConfig,
    degrade_pair,
    render_scene,
    sample_movie_ranges,
    sample_scene_range,
    sample_search_range,
)
from .textures import TexturePool


@dataclass
class Batch:
    """Images ``(B, 3, H, W)`` in [0, 1]; GT ``(B, H, W)`` px; occlusion ``(B, H, W)`` bool."""

    left: torch.Tensor
    right: torch.Tensor
    disp_left: torch.Tensor
    disp_right: torch.Tensor
    occ_left: torch.Tensor
    occ_right: torch.Tensor
    drange: tuple[int, int]  # the search range given to the model (input px)


def make_batch(
    rng: np.random.Generator,
    pool: TexturePool | None,
    batch_size: int,
    scene_cfg: SceneConfig,
    photo_cfg: PhotometricConfig | None = None,
    range_limit: float = 192.0,
    ranges: str = "uniform",
) -> Batch:
    """``ranges``: ``"uniform"`` (any span inside a random search range, stage-1 v1 training) or
    ``"movie"`` (:func:`sample_movie_ranges`: spans and signs distributed like real footage)."""
    if ranges == "movie":
        search, scene_ranges = sample_movie_ranges(rng, scene_cfg.width, batch_size, range_limit)
    elif ranges == "uniform":
        search = sample_search_range(rng, scene_cfg.width, range_limit)
        scene_ranges = [sample_scene_range(rng, search) for _ in range(batch_size)]
    else:
        raise ValueError(f"unknown range sampling {ranges!r}")
    cols: dict[str, list[np.ndarray]] = {
        k: [] for k in ("left", "right", "disp_left", "disp_right", "occ_left", "occ_right")
    }
    for scene_range in scene_ranges:
        sc = render_scene(rng, scene_range, pool, scene_cfg)
        left, right = degrade_pair(rng, sc.left, sc.right, photo_cfg or PhotometricConfig())
        cols["left"].append(left.transpose(2, 0, 1))
        cols["right"].append(right.transpose(2, 0, 1))
        for k in ("disp_left", "disp_right", "occ_left", "occ_right"):
            cols[k].append(getattr(sc, k))
    t = {k: torch.from_numpy(np.ascontiguousarray(np.stack(v))) for k, v in cols.items()}
    return Batch(**t, drange=search)


class SceneStream(torch.utils.data.IterableDataset):
    """Endless batches; batch ``i`` depends only on ``(seed, start_step + i)`` (resumable)."""

    def __init__(
        self,
        seed: int,
        start_step: int,
        batch_size: int,
        scene_cfg: SceneConfig,
        texture_root=None,
        range_limit: float = 192.0,
        texture_files=None,
        ranges: str = "uniform",
        stride: int = 1,
    ) -> None:
        super().__init__()
        self.seed, self.start_step, self.batch_size = seed, start_step, batch_size
        self.scene_cfg, self.texture_root, self.range_limit = scene_cfg, texture_root, range_limit
        self.texture_files, self.ranges, self.stride = texture_files, ranges, stride

    def __iter__(self):
        cv2.setNumThreads(1)
        torch.set_num_threads(1)
        pool = TexturePool(self.texture_root, files=self.texture_files)
        info = torch.utils.data.get_worker_info()
        wid, nw = (info.id, info.num_workers) if info is not None else (0, 1)
        # Worker k of n yields steps start+k, start+k+n, ...; the loader interleaves them in order.
        step = self.start_step + wid
        while True:
            rng = np.random.default_rng([self.seed, step])
            yield make_batch(
                rng, pool, self.batch_size, self.scene_cfg, range_limit=self.range_limit, ranges=self.ranges
            )
            step += nw
