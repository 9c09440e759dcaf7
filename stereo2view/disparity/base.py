"""Disparity backend protocol and registry.

A backend turns a :class:`~stereo2view.types.StereoPair` and a signed
:class:`~stereo2view.types.DisparityRange` into a :class:`~stereo2view.types.Disparity`
(``d = x_L - x_R`` in px at input resolution, left and right referenced). Backends register
themselves with :func:`register_backend`; the CLI builds its ``--model`` choices from
:func:`list_backends`. The built-in backends are named in :data:`BUILTIN_BACKENDS` with their
module and description, so listing them imports nothing: a module (and torch, for the learned
ones: about 3 s) is imported when one of its backends is first created or inspected.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Protocol, runtime_checkable

from ..types import Disparity, DisparityRange, StereoPair


@runtime_checkable
class DisparityBackend(Protocol):
    name: str
    version: str

    def estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity: ...


_REGISTRY: dict[str, tuple[Callable[..., DisparityBackend], str]] = {}

#: Built-in backends: name -> (module of this package that registers it, one-line description).
BUILTIN_BACKENDS: dict[str, tuple[str, str]] = {
    "sgbm": (".sgbm", "OpenCV semi-global block matching (classical)"),
    "semidense": (
        ".learned",
        "learned semi-dense stage: features + correlation, LR-checked, filled from the background side",
    ),
    "learned": (
        ".learned",
        "the full learned model: semi-dense stage, then completion and refinement (dense maps of both views)",
    ),
    "sgbm-complete": (
        ".sgbm_complete",
        "sgbm's left-right-checked map completed and refined by the learned "
        "completion network (stage-1 features as image context)",
    ),
}


def register_backend(name: str, description: str = ""):
    """Class/function decorator: register a backend factory under ``name`` (a built-in one's
    description comes from :data:`BUILTIN_BACKENDS`)."""

    def deco(factory):
        if name in _REGISTRY:
            raise ValueError(f"backend {name!r} registered twice")
        _REGISTRY[name] = (factory, description or BUILTIN_BACKENDS.get(name, ("", ""))[1])
        return factory

    return deco


def _load(name: str) -> None:
    """Import the module that registers the built-in backend ``name`` (nothing for others)."""
    if name in _REGISTRY or name not in BUILTIN_BACKENDS:
        return
    try:
        importlib.import_module(BUILTIN_BACKENDS[name][0], __package__)
    except ImportError as e:
        raise ValueError(f"model {name!r} is not available here: {e}") from e


def list_backends() -> dict[str, str]:
    """Names of the registered and built-in backends with a one-line description (imports none)."""
    found = {k: v[1] for k, v in _REGISTRY.items()}
    found.update((k, v[1]) for k, v in BUILTIN_BACKENDS.items() if k not in found)
    return dict(sorted(found.items()))


def create_backend(name: str, **kwargs) -> DisparityBackend:
    """Instantiate a registered backend; ``ValueError`` names the choices for an unknown name."""
    _load(name)
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(list_backends())}")
    return _REGISTRY[name][0](**kwargs)


def backend_accepts(name: str, keyword: str) -> bool:
    """True when backend ``name``'s factory takes the keyword argument ``keyword``."""
    import inspect

    _load(name)
    if name not in _REGISTRY:
        return False
    params = inspect.signature(_REGISTRY[name][0]).parameters
    return keyword in params


def backend_default(name: str, keyword: str):
    """The default of backend ``name``'s keyword argument ``keyword`` (``None`` when it has none)."""
    import inspect

    _load(name)
    param = inspect.signature(_REGISTRY[name][0]).parameters.get(keyword) if name in _REGISTRY else None
    return None if param is None or param.default is inspect.Parameter.empty else param.default
