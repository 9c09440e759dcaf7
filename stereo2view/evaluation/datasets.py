"""Evaluation datasets: small frozen descriptions and one reader driven by them.

Convention: every :class:`EvalSample` holds ground truth as ``d = x_left - x_right`` in pixels of
the images it comes with, referenced to the left view, ``(H, W)`` float32, **NaN = unknown**.
``gt_right`` (where a dataset has it) is ``d_right(x_R) = x_L - x_R``, same sign. ``nocc`` is True
where the GT is known *and* the pixel is visible in the other view.

Per-dataset storage (from each ``MANIFEST.md`` of the DEV data, the spec for these readers):

============== ============================ ============ ============== ==========================
dataset        GT file                      d_px         unknown        non-occluded mask
============== ============================ ============ ============== ==========================
middlebury2006 disp1.png / disp5.png uint8  value / 3    0              derived: LR check (below)
middlebury2003 disp2.png / disp6.png uint8  value / 4    0              derived: LR check (below)
middlebury2014q disp0GT.pfm (rows flipped)  value        +inf           mask0nocc.png == 255
kitti2015      disp_occ_0 uint16 PNG        value / 256  0              none (disp_noc not shipped)
sceneflow      disparity/left PFM (flipped) value        none (dense)   not occlusion/left png
motorcycle     motorcycle_disp.npz arr_0    value        +inf           none
============== ============================ ============ ============== ==========================

Middlebury 2006 and 2003 ship no occlusion mask. :func:`gt_nonoccluded` derives one from the two
GT maps with a left-right consistency check: a left pixel ``x`` with GT ``d`` is non-occluded when
``x - d`` lies in the image and ``|d - d_right(x - d)| <= 1`` px (linear lookup in the right GT).
(On Aloe this keeps ~87 % of the GT pixels; 0.5 / 1 / 2 px thresholds differ by < 0.2 points.)

Data root: ``$STEREO2VIEW_DATA`` if set, else ``../shared/data/dev`` next to the repository.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from ..disparity.postprocess import lr_check
from ..errors import InputError
from ..io.frames import read_image
from ..types import DisparityRange, StereoPair
from .readers import read_gt_map, read_png_map

log = logging.getLogger(__name__)

InvalidRule = Literal["zero", "inf", "none"]
NoccRule = Literal["none", "mask255", "occluded_mask", "lr_check"]

LR_CHECK_PX = 1.0
"""Tolerance (px) of the GT left-right consistency check used for derived non-occluded masks."""


@dataclass(frozen=True)
class SampleFiles:
    """Paths (relative to the dataset root) of one evaluation sample.

    ``views``: extra real views as ``(position, path)``, position 0 = ``left``, 1 = ``right``
    (a view at position ``p`` sees a left pixel at ``x_L - p * d``).
    """

    name: str
    left: str
    right: str
    gt: str
    gt_right: str | None = None
    nocc: str | None = None
    views: tuple[tuple[float, str], ...] = ()


@dataclass(frozen=True)
class DatasetSpec:
    """How one dataset stores its samples.

    ``scale``: ``d_px = stored value * scale``. ``invalid``: which stored value means unknown
    (``zero``, ``inf`` = non-finite, ``none`` = dense). ``nocc``: where the non-occluded mask comes
    from (``mask255`` = a PNG with 255 = non-occluded, ``occluded_mask`` = a PNG, non-zero =
    occluded, ``lr_check`` = derived from ``gt``/``gt_right``, ``none``). ``margin``: the default
    search range is ``0 .. ceil(max GT) + margin`` (all DEV GT is ``d >= 0``).
    """

    name: str
    root: str
    samples: tuple[SampleFiles, ...]
    scale: float = 1.0
    invalid: InvalidRule = "none"
    nocc: NoccRule = "none"
    margin: int = 4
    description: str = ""

    def default_range(self, gt: np.ndarray) -> DisparityRange:
        """``0 .. ceil(max GT) + margin``, the range the ``plain`` protocol searches."""
        dmax = float(np.nanmax(gt)) if np.isfinite(gt).any() else 0.0
        return DisparityRange(0.0, float(math.ceil(dmax) + self.margin))


@dataclass(frozen=True)
class EvalSample:
    """One stereo pair with ground truth (see the module docstring for the conventions).

    ``views``: extra real views keyed by position (0 = left, 1 = right), ``(H, W, 3)`` float32.
    """

    name: str
    dataset: str
    pair: StereoPair
    gt: np.ndarray
    nocc: np.ndarray | None
    default_range: DisparityRange
    gt_right: np.ndarray | None = None
    views: Mapping[float, np.ndarray] = field(default_factory=dict)


def _m2006(scene: str) -> SampleFiles:
    views = tuple(((k - 1) / 4.0, f"{scene}/view{k}.png") for k in range(7))
    return SampleFiles(
        scene,
        f"{scene}/view1.png",
        f"{scene}/view5.png",
        f"{scene}/disp1.png",
        gt_right=f"{scene}/disp5.png",
        views=views,
    )


DATASETS: dict[str, DatasetSpec] = {
    spec.name: spec
    for spec in (
        DatasetSpec(
            "middlebury2006",
            "middlebury2006_third",
            tuple(
                _m2006(s)
                for s in ("Aloe", "Bowling1", "Cloth1", "Flowerpots", "Lampshade1", "Midd1", "Rocks1")
            ),
            scale=1 / 3,
            invalid="zero",
            nocc="lr_check",
            description="Middlebury 2006 ThirdSize, view1/view5 with 7 views (DEV: 7 scenes)",
        ),
        DatasetSpec(
            "middlebury2003",
            "middlebury2003_quarter",
            (
                SampleFiles(
                    "Cones", "cones/im2.png", "cones/im6.png", "cones/disp2.png", gt_right="cones/disp6.png"
                ),
            ),
            scale=1 / 4,
            invalid="zero",
            nocc="lr_check",
            description="Middlebury 2003 quarter size, im2/im6",
        ),
        DatasetSpec(
            "middlebury2014q",
            "middeval3_trainingQ",
            (
                SampleFiles(
                    "Motorcycle",
                    "Motorcycle/im0.png",
                    "Motorcycle/im1.png",
                    "Motorcycle/disp0GT.pfm",
                    gt_right="Motorcycle/disp1GT.pfm",
                    nocc="Motorcycle/mask0nocc.png",
                ),
            ),
            scale=1.0,
            invalid="inf",
            nocc="mask255",
            description="MiddEval3 trainingQ (Middlebury 2014, quarter size)",
        ),
        DatasetSpec(
            "kitti2015",
            "kitti2015/training",
            (
                SampleFiles(
                    "000046_10", "image_2/000046_10.png", "image_3/000046_10.png", "disp_occ_0/000046_10.png"
                ),
            ),
            scale=1 / 256,
            invalid="zero",
            nocc="none",
            description="KITTI 2015 training, sparse disp_occ_0",
        ),
        DatasetSpec(
            "sceneflow",
            "sceneflow_sample",
            (
                SampleFiles(
                    "A-0032-0006",
                    "RGB_cleanpass/left/A-0032-0006.png",
                    "RGB_cleanpass/right/A-0032-0006.png",
                    "disparity/left/A-0032-0006.pfm",
                    gt_right="disparity/right/A-0032-0006.pfm",
                    nocc="occlusion/left/A-0032-0006.png",
                ),
            ),
            scale=1.0,
            invalid="none",
            nocc="occluded_mask",
            description="SceneFlow FlyingThings3D-style sample, cleanpass, dense",
        ),
        DatasetSpec(
            "motorcycle",
            "skimage_motorcycle",
            (
                SampleFiles(
                    "motorcycle", "motorcycle_left.png", "motorcycle_right.png", "motorcycle_disp.npz"
                ),
            ),
            scale=1.0,
            invalid="inf",
            nocc="none",
            description="scikit-image stereo_motorcycle (Middlebury 2014 Motorcycle, 1/4)",
        ),
    )
}


def data_root(root: str | Path | None = None) -> Path:
    """The folder holding the dataset folders: ``root``, ``$STEREO2VIEW_DATA`` or ``../shared/data/dev``."""
    if root is None:
        env = os.environ.get("STEREO2VIEW_DATA")
        root = Path(env) if env else Path(__file__).resolve().parents[2].parent / "shared" / "data" / "dev"
    return Path(root)


def get_dataset(name: str) -> DatasetSpec:
    """The description registered as ``name``; ``S2VError`` names the choices otherwise."""
    if name not in DATASETS:
        raise InputError(f"unknown dataset {name!r}; choose one of: {', '.join(DATASETS)}")
    return DATASETS[name]


def dataset_available(name: str, root: str | Path | None = None) -> bool:
    """True when every file of dataset ``name`` exists under the data root."""
    spec = get_dataset(name)
    base = data_root(root) / spec.root
    return all((base / p).is_file() for s in spec.samples for p in _sample_paths(s))


def _sample_paths(s: SampleFiles) -> list[str]:
    paths = [s.left, s.right, s.gt] + [p for p in (s.gt_right, s.nocc) if p]
    return paths + [p for _, p in s.views]


def decode_gt(raw: np.ndarray, spec: DatasetSpec) -> np.ndarray:
    """Stored values -> ``d_px`` float32 with NaN for unknown, following ``spec``."""
    raw = np.asarray(raw, dtype=np.float32)
    unknown = ~np.isfinite(raw)  # never a disparity, whatever the rule (``inf`` rule: exactly these)
    if spec.invalid == "zero":
        unknown |= raw == 0
    d = raw * np.float32(spec.scale)
    d[unknown] = np.nan
    return d


def gt_nonoccluded(gt_left: np.ndarray, gt_right: np.ndarray, threshold: float = LR_CHECK_PX) -> np.ndarray:
    """Left pixels whose GT is known and consistent with the right-view GT (bool ``(H, W)``).

    Convention: ``gt_left`` is ``d(x_L)``, ``gt_right`` is ``d_right(x_R)``, both ``x_L - x_R``
    with NaN = unknown. A left pixel passes when ``x_L - d`` is inside the image and
    ``|d - d_right(x_L - d)| <= threshold`` (:func:`~stereo2view.disparity.postprocess.lr_check`,
    sub-pixel lookup). Pixels that fail are occluded in the right view (or have no GT).
    """
    if gt_left.shape != gt_right.shape or gt_left.ndim != 2:
        raise ValueError(f"GT maps must be equal (H, W) shapes, got {gt_left.shape} and {gt_right.shape}")
    return lr_check(gt_left, gt_right, tol=threshold)[0] & np.isfinite(gt_left)


def load_sample(spec: DatasetSpec, files: SampleFiles, root: str | Path | None = None) -> EvalSample:
    """Read one sample of ``spec`` (see the module docstring for what each field holds)."""
    base = data_root(root) / spec.root
    missing = [p for p in _sample_paths(files) if not (base / p).is_file()]
    if missing:
        raise InputError(
            f"dataset {spec.name}: {base / missing[0]} not found "
            f"(set STEREO2VIEW_DATA or --data-root to the folder holding {spec.root}/)"
        )
    left, dtype = read_image(base / files.left)
    right, _ = read_image(base / files.right)
    pair = StereoPair(left, right, dtype=dtype)
    gt = decode_gt(read_gt_map(base / files.gt), spec)
    if gt.shape != left.shape[:2]:
        raise InputError(f"{spec.name}/{files.name}: GT is {gt.shape[::-1]}, images {left.shape[1::-1]}")
    gt_right = decode_gt(read_gt_map(base / files.gt_right), spec) if files.gt_right else None

    nocc: np.ndarray | None = None
    if spec.nocc == "mask255" and files.nocc:
        nocc = (read_png_map(base / files.nocc) == 255) & np.isfinite(gt)
    elif spec.nocc == "occluded_mask" and files.nocc:
        nocc = (read_png_map(base / files.nocc) == 0) & np.isfinite(gt)
    elif spec.nocc == "lr_check" and gt_right is not None:
        nocc = gt_nonoccluded(gt, gt_right)

    known_views = {0.0: left, 1.0: right}
    views = {
        pos: known_views[pos] if pos in known_views else read_image(base / p)[0] for pos, p in files.views
    }
    log.debug(
        "loaded %s/%s: %dx%d, GT density %.3f",
        spec.name,
        files.name,
        pair.width,
        pair.height,
        float(np.isfinite(gt).mean()),
    )
    return EvalSample(files.name, spec.name, pair, gt, nocc, spec.default_range(gt), gt_right, views)


def iter_samples(
    name: str, root: str | Path | None = None, samples: tuple[str, ...] | None = None
) -> Iterator[EvalSample]:
    """Yield the samples of dataset ``name`` (optionally only those named in ``samples``)."""
    spec = get_dataset(name)
    chosen = [s for s in spec.samples if samples is None or s.name in samples]
    if samples is not None and not chosen:
        raise InputError(f"dataset {name} has no sample named {', '.join(samples)}")
    for files in chosen:
        yield load_sample(spec, files, root)
