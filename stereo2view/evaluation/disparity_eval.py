"""Disparity evaluation protocols: plain, shift (signed GT range) and range (wide search).

Convention: ``d = x_L - x_R`` in px at input resolution, left-referenced; GT NaN = unknown.

Protocols, run on every sample of every dataset with every backend:

* ``plain``: the pair as stored, searched over the dataset's default range
  ``0 .. ceil(max GT) + margin`` (:meth:`DatasetSpec.default_range`).
* ``shift``: the right view moves ``s = ceil(D / 2)`` px to the right (``D`` = plain ``dmax``), so
  every disparity becomes ``d' = d - s`` and the GT range is signed (about ``-D/2 .. D/2``); the
  search range is the plain one minus ``s``. No content is cropped: the right view is padded by
  ``s`` columns on its left and the left view by ``s`` columns on its right (``edge`` replicate by
  default, or ``reflect``), so both are ``W + s`` wide and every original pixel is kept. The padded
  columns of the right view are where the original right view had no content (``x_R < 0``), and
  the padded columns of the left view are never scored. The prediction is cropped back to the
  original ``W`` left columns and ``s`` is **added to the prediction** (``d = d' + s``) before it
  is compared with the unchanged GT on exactly the pixels ``plain`` uses.
* ``range``: the stored pair with a wide signed range ``-R .. R`` (``R = 192`` by default,
  clamped to ``W - 1`` so it fits the image).

Each run is scored twice (:func:`~.metrics.region_metrics`): ``dense`` = ``Disparity.left`` on all
GT pixels (``all``) and non-occluded ones (``noc``, where the dataset has a mask); ``valid`` =
only ``Disparity.valid`` pixels, with their density. ``delta_bad2`` compares a protocol with
``plain`` on the same pixels: ``dense_*`` = ``|bad2 - bad2_plain|`` of the dense maps (same GT
pixels by construction), ``common_*`` = the same on the pixels valid in both runs.

Means over a dataset's samples are unweighted means of the per-sample numbers (NaN skipped).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import cv2
import numpy as np

from ..disparity.base import DisparityBackend, create_backend
from ..errors import S2VError
from ..types import Disparity, DisparityRange, StereoPair
from .datasets import EvalSample, get_dataset, iter_samples
from .metrics import region_metrics

log = logging.getLogger(__name__)

PROTOCOLS = ("plain", "shift", "range")
WIDE_RANGE = 192
PadMode = Literal["edge", "reflect"]
_BORDER = {"edge": cv2.BORDER_REPLICATE, "reflect": cv2.BORDER_REFLECT}


def shift_pair(pair: StereoPair, shift: int, pad: PadMode = "edge") -> StereoPair:
    """Move the right view ``shift`` px to the right without losing columns: ``d' = d - shift``.

    Returns a pair ``W + shift`` wide: left view padded on its right, right view padded on its
    left (``pad`` = ``edge`` or ``reflect``). Left pixel ``x`` keeps its column. ``shift >= 0``.
    """
    if shift < 0 or int(shift) != shift:
        raise ValueError(f"shift must be a non-negative integer, got {shift}")
    if shift == 0:
        return pair
    border = _BORDER[pad]
    left = cv2.copyMakeBorder(pair.left, 0, 0, 0, shift, border)  # (H, W + s, 3)
    right = cv2.copyMakeBorder(pair.right, 0, 0, shift, 0, border)  # (H, W + s, 3)
    return StereoPair(left, right, pair.index, pair.dtype, pair.time)


def protocol_input(
    sample: EvalSample, protocol: str, wide_range: int = WIDE_RANGE, pad: PadMode = "edge"
) -> tuple[StereoPair, DisparityRange, int]:
    """The pair, search range and shift ``s`` that ``protocol`` runs (``d_original = d_run + s``)."""
    base = sample.default_range
    if protocol == "plain":
        return sample.pair, base, 0
    if protocol == "shift":
        s = int(math.ceil(base.dmax / 2))
        return shift_pair(sample.pair, s, pad), DisparityRange(base.dmin - s, base.dmax - s), s
    if protocol == "range":
        r = min(int(wide_range), sample.pair.width - 1)
        return sample.pair, DisparityRange(-r, r), 0
    raise S2VError(f"unknown protocol {protocol!r}; choose from: {', '.join(PROTOCOLS)}")


def _to_original(disp: Disparity, width: int, shift: int) -> tuple[np.ndarray, np.ndarray]:
    """Dense left map and valid mask cropped to ``width`` columns, in original disparities."""
    return disp.left[:, :width] + np.float32(shift), disp.valid[:, :width]


def _delta_bad2(a: dict, b: dict, key: str) -> dict[str, float]:
    return {f"{key}_{r}": abs(a[r]["bad2"] - b[r]["bad2"]) for r in a if r in b}


def evaluate_sample(
    backend: DisparityBackend,
    sample: EvalSample,
    protocols: Iterable[str] = PROTOCOLS,
    wide_range: int = WIDE_RANGE,
    pad: PadMode = "edge",
) -> dict[str, dict[str, Any]]:
    """Run ``backend`` on one sample under each protocol; one record per protocol (module doc)."""
    records: dict[str, dict[str, Any]] = {}
    maps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    w = sample.pair.width
    for proto in protocols:
        pair, drange, s = protocol_input(sample, proto, wide_range, pad)
        t0 = time.perf_counter()
        disp = backend.estimate(pair, drange)
        seconds = time.perf_counter() - t0
        pred, valid = _to_original(disp, w, s)
        maps[proto] = (pred, valid)
        rec: dict[str, Any] = {
            "range": [drange.dmin, drange.dmax],
            "shift": s,
            "seconds": seconds,
            "dense": region_metrics(pred, sample.gt, sample.nocc),
            "valid": region_metrics(pred, sample.gt, sample.nocc, valid=valid),
        }
        log.info(
            "%s/%s %s %s [%s]: bad2 %.2f %% dense, %.2f %% valid (density %.1f %%), %.2f s",
            sample.dataset,
            sample.name,
            backend.name,
            proto,
            drange,
            rec["dense"]["all"]["bad2"],
            rec["valid"]["all"]["bad2"],
            rec["valid"]["all"]["density"],
            seconds,
        )
        records[proto] = rec
    if "plain" in maps:
        p_pred, p_valid = maps["plain"]
        for proto, (pred, valid) in maps.items():
            if proto == "plain":
                continue
            common = p_valid & valid
            delta = _delta_bad2(records[proto]["dense"], records["plain"]["dense"], "dense")
            delta.update(
                _delta_bad2(
                    region_metrics(pred, sample.gt, sample.nocc, valid=common),
                    region_metrics(p_pred, sample.gt, sample.nocc, valid=common),
                    "common",
                )
            )
            records[proto]["delta_bad2"] = delta
    return records


def create_backends(
    names: Iterable[str], backend_kwargs: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, DisparityBackend]:
    """Instantiate registered backends by name (``backend_kwargs[name]`` passed on); ``S2VError``
    names the choices for an unknown one."""
    kwargs = backend_kwargs or {}
    out = {}
    for n in names:
        try:
            out[n] = create_backend(n, **kwargs.get(n, {}))
        except (TypeError, ValueError) as exc:  # unknown name, or options the factory rejects
            what = f" with options {dict(kwargs[n])}" if kwargs.get(n) else ""
            raise S2VError(f"{n}{what}: {exc}") from None
    return out


def mean_tree(trees: list[Mapping[str, Any]]) -> dict[str, Any]:
    """Element-wise mean of nested dicts of numbers (NaN skipped; non-numeric leaves dropped)."""
    out: dict[str, Any] = {}
    keys = [k for t in trees for k in t]
    for k in dict.fromkeys(keys):
        vals = [t[k] for t in trees if k in t]
        if all(isinstance(v, Mapping) for v in vals):
            out[k] = mean_tree(vals)
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
            finite = [float(v) for v in vals if not math.isnan(v)]
            out[k] = float(np.mean(finite)) if finite else float("nan")
    return out


def evaluate_disparity(
    dataset_names: Iterable[str],
    backend_names: Iterable[str],
    protocols: Iterable[str] = PROTOCOLS,
    *,
    root: str | None = None,
    samples: tuple[str, ...] | None = None,
    wide_range: int = WIDE_RANGE,
    pad: PadMode = "edge",
    backend_kwargs: Mapping[str, Mapping[str, Any]] | None = None,
) -> dict[str, Any]:
    """Evaluate registered backends on datasets under the protocols (see the module docstring).

    Returns ``{"config": {...}, "datasets": {dataset: {"samples": {sample: {backend: {protocol:
    record}}}, "mean": {backend: {protocol: record}}}}}`` where a record holds ``range``,
    ``shift``, ``seconds``, ``dense``/``valid`` -> ``all``/``noc`` -> metrics
    (:mod:`~.metrics`) and, except for ``plain``, ``delta_bad2``.
    """
    dataset_names, backend_names, protocols = list(dataset_names), list(backend_names), list(protocols)
    for p in protocols:
        if p not in PROTOCOLS:
            raise S2VError(f"unknown protocol {p!r}; choose from: {', '.join(PROTOCOLS)}")
    for d in dataset_names:
        get_dataset(d)  # fail on a bad name before any work
    backends = create_backends(backend_names, backend_kwargs)
    result: dict[str, Any] = {
        "config": {
            "datasets": dataset_names,
            "backends": backend_names,
            "protocols": protocols,
            "wide_range": wide_range,
            "pad": pad,
            "versions": {n: getattr(b, "version", "") for n, b in backends.items()},
        },
        "datasets": {},
    }
    if samples is not None and not any(
        f.name in samples for d in dataset_names for f in get_dataset(d).samples
    ):
        raise S2VError(f"no sample named {', '.join(samples)} in {', '.join(dataset_names)}")
    for dname in dataset_names:
        chosen = (
            None
            if samples is None
            else tuple(f.name for f in get_dataset(dname).samples if f.name in samples)
        )
        if chosen == ():
            continue
        per_sample: dict[str, dict[str, Any]] = {}
        for sample in iter_samples(dname, root, chosen):
            per_sample[sample.name] = {
                bname: evaluate_sample(b, sample, protocols, wide_range, pad) for bname, b in backends.items()
            }
        mean = {bname: mean_tree([rec[bname] for rec in per_sample.values()]) for bname in backend_names}
        result["datasets"][dname] = {"samples": per_sample, "mean": mean}
    return result
