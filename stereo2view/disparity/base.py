"""Disparity backend protocol and registry.

A backend turns a :class:`~stereo2view.types.StereoPair` and a signed
:class:`~stereo2view.types.DisparityRange` into a :class:`~stereo2view.types.Disparity`
(``d = x_L - x_R`` in px at input resolution, left and right referenced). Backends register
themselves with :func:`register_backend`; the CLI builds its ``--model`` choices from
:func:`list_backends`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

from ..types import Disparity, DisparityRange, StereoPair


@runtime_checkable
class DisparityBackend(Protocol):
    name: str
    version: str

    def estimate(self, pair: StereoPair, drange: DisparityRange) -> Disparity: ...


_REGISTRY: dict[str, tuple[Callable[..., DisparityBackend], str]] = {}


def register_backend(name: str, description: str = ""):
    """Class/function decorator: register a backend factory under ``name``."""

    def deco(factory):
        if name in _REGISTRY:
            raise ValueError(f"backend {name!r} registered twice")
        _REGISTRY[name] = (factory, description)
        return factory

    return deco


def _load_builtin() -> None:
    # Importing the modules registers the built-in backends.
    from . import sgbm  # noqa: F401

    try:
        from . import learned, sgbm_complete  # noqa: F401
    except ImportError:  # learned backends not available yet
        pass


def list_backends() -> dict[str, str]:
    """Names of the registered backends with a one-line description."""
    _load_builtin()
    return {k: v[1] for k, v in sorted(_REGISTRY.items())}


def create_backend(name: str, **kwargs) -> DisparityBackend:
    """Instantiate a registered backend; ``ValueError`` names the choices for an unknown name."""
    _load_builtin()
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; choose one of: {', '.join(sorted(_REGISTRY))}")
    return _REGISTRY[name][0](**kwargs)


def backend_accepts(name: str, keyword: str) -> bool:
    """True when backend ``name``'s factory takes the keyword argument ``keyword``."""
    import inspect

    _load_builtin()
    if name not in _REGISTRY:
        return False
    params = inspect.signature(_REGISTRY[name][0]).parameters
    return keyword in params


def backend_default(name: str, keyword: str):
    """The default of backend ``name``'s keyword argument ``keyword`` (``None`` when it has none)."""
    import inspect

    _load_builtin()
    param = inspect.signature(_REGISTRY[name][0]).parameters.get(keyword) if name in _REGISTRY else None
    return None if param is None or param.default is inspect.Parameter.empty else param.default
