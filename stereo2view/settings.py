"""Declarative settings: one description per setting, in the stage config's dataclass field.

A stage config (:mod:`stereo2view.config`) declares each user-settable field with
:func:`setting`, which stores a :class:`Setting` in the field's metadata: its value kind, help
text, limits, choices and (when they differ from the field's) its flat key, TOML key and flag.
Everything else is generated from that one description:

* the flat key (``explicit`` settings of :func:`stereo2view.config.build_config`, top-level
  preset keys) and the TOML ``[table] name`` of presets;
* the value parser shared by presets and the CLI (:meth:`Setting.parse`) and the check run again
  when a config is built directly (:meth:`Setting.check`);
* the argparse flag, its type, choices, metavar and the ``(default ...)`` of ``--help``
  (:mod:`stereo2view.cli.convert` builds the parser from :func:`collect`).

Adding a setting is one ``setting(...)`` field plus the code that uses it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = ["Setting", "setting", "collect", "KINDS", "parse_options"]

#: Value kinds and what they accept (TOML value or CLI text).
KINDS = {
    "bool": "true or false",
    "int": "an integer",
    "float": "a number",
    "str": "a string",
    "floats": "a list of numbers",
    "names": "a comma-separated list or a list of names",
    "grid": "COLSxROWS",
    "range": "MIN MAX or 'auto'",
    "px_or_auto": "a number of px or 'auto'",
    "percent": "a percentage such as 2% (or 2)",
    "options": "a table of KEY = VALUE (CLI: KEY=VALUE)",
}

_META = "stereo2view.setting"


@dataclass(frozen=True)
class Setting:
    """The description of one setting (see the module docstring).

    ``key``: flat name, unique over all settings. ``table``/``name``: where a preset sets it
    (``[table] name = value``). ``field``: the stage-config field it fills (``None``: derived by
    :func:`stereo2view.config.config_from_settings`, like ``views``). ``kind``: one of
    :data:`KINDS`. ``default``: shown by ``--help`` (as ``default_text`` when given).
    ``minimum``: lower limit of numbers (``strict``: the limit itself is excluded).
    ``choices``: allowed values (a callable is evaluated lazily and only used for the CLI).
    ``exclusive``: settings sharing this group name describe the same thing (one flag at a time;
    setting one drops the others from a preset).
    """

    key: str
    table: str
    name: str
    field: str | None
    kind: str
    help: str | Callable[[], str]
    default: Any = None
    default_text: str | None = None
    flag: str = ""
    metavar: str | tuple[str, ...] | None = None
    choices: tuple[str, ...] | Callable[[], Iterable[str]] | None = None
    minimum: float | None = None
    strict: bool = False
    exclusive: str | None = None
    owner: type | None = dataclasses.field(default=None, compare=False, repr=False)

    # -- values ---------------------------------------------------------------------------

    def parse(self, value: Any) -> Any:
        """A TOML or CLI value as the normalised setting value; ``ValueError`` says why not."""
        out = _PARSERS[self.kind](value)
        self.check(out)
        return out

    def check(self, value: Any) -> None:
        """``ValueError`` unless the (parsed) ``value`` is within the choices and limits."""
        if value is None:
            return
        choices = self.choices if isinstance(self.choices, tuple) else None
        items = value if self.kind == "names" else (value,)
        if choices is not None:
            for v in items:
                if v not in choices:
                    raise ValueError(f"unknown {self.flag} {v!r}; choose one of: {', '.join(choices)}")
        if self.kind in ("floats", "float"):
            vals = value if self.kind == "floats" else (value,)
            if not all(math.isfinite(v) for v in vals):
                raise ValueError(f"must be finite numbers, got {value}")
        if self.minimum is not None and self.kind in ("int", "float", "grid"):
            vals = value if self.kind == "grid" else (value,)
            bad = [v for v in vals if (v <= self.minimum if self.strict else v < self.minimum)]
            if bad:
                op = ">" if self.strict else ">="
                raise ValueError(f"must be {op} {self.minimum:g}, got {_text(self.kind, value)}")

    def to_text(self, value: Any) -> str:
        """``value`` written as command-line arguments (``--range -8 24``, ``--swap-eyes``)."""
        if self.kind == "bool":  # a setting on by default is turned off with --no-<flag>
            if self.default is True:
                return "" if value else "--no-" + self.flag[2:]
            return self.flag if value else ""
        if self.kind == "options":
            return " ".join(f"{self.flag} {k}={v}" for k, v in value.items())
        return f"{self.flag} {_text(self.kind, value)}"

    # -- help -----------------------------------------------------------------------------

    def help_text(self) -> str:
        """Help of the flag with its default: ``... (default 1)``."""
        text = self.help() if callable(self.help) else self.help
        if self.default_text is not None:
            return f"{text} (default {self.default_text})"
        if self.kind == "bool" or self.default is None or self.default in ((), {}):
            return text
        return f"{text} (default {_text(self.kind, self.default)})"


def _text(kind: str, value: Any) -> str:
    if kind == "names":
        return ",".join(value)
    if kind == "grid":
        return f"{value[0]}x{value[1]}"
    if kind == "percent":
        return f"{value:g}%"
    if kind in ("floats", "range") and isinstance(value, tuple):
        return " ".join(f"{v:g}" for v in value)
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def setting(
    default: Any = dataclasses.MISSING,
    *,
    help: str | Callable[[], str],
    kind: str | None = None,
    default_factory: Callable[[], Any] | None = None,
    key: str | None = None,
    table: str | None = None,
    name: str | None = None,
    flag: str | None = None,
    default_text: str | None = None,
    metavar: str | tuple[str, ...] | None = None,
    choices: tuple[str, ...] | Callable[[], Iterable[str]] | None = None,
    minimum: float | None = None,
    strict: bool = False,
    exclusive: str | None = None,
) -> Any:
    """A dataclass field that is also a setting (see :class:`Setting` for the arguments).

    ``kind`` defaults to the type of ``default`` (bool, int, float, str). ``key`` defaults to
    the field name, ``table`` to the class's ``TABLE``, ``name`` to ``key`` and ``flag`` to
    ``--key`` with dashes.
    """
    shown = default_factory() if default_factory is not None else default
    if kind is None:
        kind = {bool: "bool", int: "int", float: "float", str: "str"}[type(shown)]
    if kind not in KINDS:
        raise ValueError(f"unknown setting kind {kind!r}")
    meta = dict(
        key=key,
        table=table,
        name=name,
        flag=flag,
        kind=kind,
        help=help,
        default=shown,
        default_text=default_text,
        metavar=metavar,
        choices=choices,
        minimum=minimum,
        strict=strict,
        exclusive=exclusive,
    )
    if default_factory is not None:
        return dataclasses.field(default_factory=default_factory, metadata={_META: meta})
    return dataclasses.field(default=default, metadata={_META: meta})


def derived(key: str, table: str, default: Any, **kw: Any) -> Setting:
    """A setting with no field of its own (the builder derives fields from it, like ``views``)."""
    kind = kw.pop("kind", None) or {bool: "bool", int: "int", float: "float", str: "str"}[type(default)]
    return Setting(
        key=key,
        table=table,
        name=kw.pop("name", key),
        field=None,
        kind=kind,
        default=default,
        flag=kw.pop("flag", "--" + key.replace("_", "-")),
        **kw,
    )


def fields_of(cls: type) -> list[Setting]:
    """The settings declared in the fields of the dataclass ``cls`` (in field order)."""
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata.get(_META)
        if meta is None:
            continue
        m = dict(meta)
        key = m.pop("key") or f.name
        table = m.pop("table") or cls.TABLE  # type: ignore[attr-defined]
        name = m.pop("name") or key
        flag = m.pop("flag") or "--" + key.replace("_", "-")
        out.append(Setting(key=key, table=table, name=name, field=f.name, flag=flag, owner=cls, **m))
    return out


def collect(*groups: type | Setting) -> dict[str, Setting]:
    """Every setting of the given stage classes and derived settings, by key, in order."""
    out: dict[str, Setting] = {}
    for g in groups:
        for s in [g] if isinstance(g, Setting) else fields_of(g):
            if s.key in out:
                raise ValueError(f"setting {s.key!r} declared twice")
            out[s.key] = s
    return out


# ---------------------------------------------------------------------------------------------
# Value parsers: TOML values (numbers, strings, lists, tables) and CLI text alike


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    raise ValueError("expected true or false")


def _int(v: Any) -> int:
    if isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()):
        raise ValueError("expected an integer")
    try:
        return int(v)
    except (TypeError, ValueError):
        raise ValueError(f"expected an integer, got {v!r}") from None


def _float(v: Any) -> float:
    if isinstance(v, bool):
        raise ValueError("expected a number")
    try:
        return float(v)
    except (TypeError, ValueError):
        raise ValueError(f"expected a number, got {v!r}") from None


def _str(v: Any) -> str:
    if not isinstance(v, str):
        raise ValueError("expected a string")
    return v


def _floats(v: Any) -> tuple[float, ...]:
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return (float(v),)
    if isinstance(v, str):
        v = v.replace(",", " ").split()
    return tuple(_float(x) for x in v)


def _names(v: Any) -> tuple[str, ...]:
    if isinstance(v, str):
        v = v.split(",")
    names = tuple(dict.fromkeys(str(x).strip().lower() for x in v if str(x).strip()))
    if not names:
        raise ValueError("expected at least one name")
    return names


def _grid(v: Any) -> tuple[int, int]:
    if isinstance(v, str):
        v = v.lower().split("x")
    vals = tuple(_int(x) for x in v)
    if len(vals) != 2:
        raise ValueError("expected COLSxROWS")
    return vals  # type: ignore[return-value]


def _range(v: Any) -> tuple[float, float] | str:
    """``MIN MAX`` or ``"auto"`` (estimated from the input, see stereo2view.disparity.autorange)."""
    if isinstance(v, str) and v.strip().lower() == "auto":
        return "auto"
    vals = _floats(v)
    if len(vals) != 2:
        raise ValueError("expected two numbers MIN MAX")
    return vals  # type: ignore[return-value]


def _px_or_auto(v: Any) -> float | str:
    """A number (px) or ``"auto"``."""
    if isinstance(v, str) and v.strip().lower() == "auto":
        return "auto"
    out = _float(v)
    if not math.isfinite(out):
        raise ValueError(f"expected a finite number or 'auto', got {v!r}")
    return out


def _percent(v: Any) -> float:
    """``2%``, ``"2"`` or ``2`` -> ``2.0`` (percent)."""
    if isinstance(v, str):
        v = v.strip().removesuffix("%").strip()
    out = _float(v)
    if not math.isfinite(out) or out <= 0:
        raise ValueError(f"expected a percentage above 0, got {v!r}")
    return out


def _scalar(text: str) -> Any:
    """A CLI ``VALUE`` as TOML would read it (``7``, ``0.5``, ``true``, ``"x"``), else the text."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _options(v: Any) -> dict[str, Any]:
    """A mapping, or ``KEY=VALUE`` strings (the CLI's repeated flag)."""
    if isinstance(v, Mapping):
        items = dict(v)
    else:
        items = {}
        for item in [v] if isinstance(v, str) else v:
            k, sep, val = str(item).partition("=")
            if not sep or not k.strip():
                raise ValueError(f"expected KEY=VALUE, got {item!r}")
            items[k.strip()] = _scalar(val.strip())
    if not all(isinstance(k, str) and k.isidentifier() for k in items):
        raise ValueError("option names must be identifiers")
    return items


def parse_options(items: Any) -> dict[str, Any]:
    """``KEY=VALUE`` strings (or a mapping) as backend keyword arguments, values read as TOML
    reads them (``7``, ``0.5``, ``true``, ``"x"``); ``ValueError`` on a malformed one."""
    return _options(items)


_PARSERS: dict[str, Callable[[Any], Any]] = {
    "bool": _bool,
    "int": _int,
    "float": _float,
    "str": _str,
    "floats": _floats,
    "names": _names,
    "grid": _grid,
    "range": _range,
    "px_or_auto": _px_or_auto,
    "percent": _percent,
    "options": _options,
}
