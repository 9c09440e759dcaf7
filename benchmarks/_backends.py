"""Backend specs of the benchmarks' command lines: ``NAME[:KEY=VALUE,...]``."""

from __future__ import annotations

from stereo2view.disparity.base import DisparityBackend, create_backend
from stereo2view.settings import parse_options


def backend_from_spec(spec: str) -> DisparityBackend:
    """``NAME[:KEY=VALUE,...]`` -> the registered backend ``NAME`` made with those options (parsed
    as ``--model-option`` values are)."""
    name, _, opts = spec.partition(":")
    return create_backend(name, **parse_options([o for o in opts.split(",") if o]))
