"""Checks for parameter fields: a bad value is a ValueError naming the field, the value and what is allowed."""
from __future__ import annotations

import dataclasses
import math
import numbers


class FieldError(ValueError):
    """A bad value of one field: str is ``<field><detail>``, e.g. ``radius = -1: must be > 0 [m]``;
    `within(prefix)` names the field under a table (``obstacles[2].radius``)."""

    def __init__(self, field: str, detail: str, source: str | None = None) -> None:
        self.field, self.detail, self.source = field, detail, source
        super().__init__(f"{self._head(source)}{field}{detail}")

    @staticmethod
    def _head(source: str | None) -> str:
        return f"{source}: " if source else ""

    def within(self, prefix: str, source: str | None = None) -> "FieldError":
        """The same error with the field named under `prefix` (``prefix.field``), from `source`."""
        return type(self)(f"{prefix}.{self.field}" if prefix else self.field, self.detail,
                          source if source is not None else self.source)


def bad(name: str, value, allowed: str) -> FieldError:
    """The error for field `name` holding `value`: ``name = value: allowed``."""
    return FieldError(name, f" = {_short(value)}: {allowed}")


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and type(value).__name__ != "bool_"


def finite(name: str, value, lo: float = -math.inf, hi: float = math.inf, strict: bool = False,
           unit: str = "") -> float:
    """`value` as a float if it is a finite number in [lo, hi] (lo excluded when `strict`)."""
    ok = _is_number(value) and math.isfinite(value) and value <= hi and (value > lo if strict else value >= lo)
    if not ok:
        parts = []
        if math.isfinite(lo):
            parts.append(f"{'>' if strict else '>='} {lo:g}")
        if math.isfinite(hi):
            parts.append(f"<= {hi:g}")
        bound = (" " + " and ".join(parts)) if parts else ""
        raise bad(name, value, f"must be a finite number{bound}{' ' + unit if unit else ''}")
    return float(value)


def vector(name: str, value, n: int, lo: float = -math.inf, hi: float = math.inf, strict: bool = False,
           unit: str = "") -> tuple[float, ...]:
    """`value` as a tuple of n floats, each checked as `finite(f"{name}[i]", …)`."""
    try:
        vals = tuple(value)
    except TypeError:
        vals = None
    if vals is None or len(vals) != n or isinstance(value, (str, bytes)):
        raise bad(name, value, f"must be {n} numbers{' [' + unit + ']' if unit else ''}")
    return tuple(finite(f"{name}[{i}]", v, lo, hi, strict, unit) for i, v in enumerate(vals))


def flag(name: str, value) -> bool:
    """`value` if it is a bool."""
    if not isinstance(value, bool):
        raise bad(name, value, "must be true or false")
    return value


def integer(name: str, value, lo: int | None = None, hi: int | None = None) -> int:
    """`value` if it is an integer (not a bool) in [lo, hi]."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, bool) and type(value).__name__ != "bool_"
    if not ok or (lo is not None and value < lo) or (hi is not None and value > hi):
        bound = " and ".join(b for b in (f">= {lo}" if lo is not None else "", f"<= {hi}" if hi is not None else "") if b)
        raise bad(name, value, f"must be an integer{' ' + bound if bound else ''}")
    return int(value)


def choice(name: str, value, allowed) -> str:
    """`value` if it is one of `allowed`."""
    if not isinstance(value, str) or value not in allowed:
        raise bad(name, value, f"expected one of {', '.join(allowed)}")
    return value


def names(name: str, value, allowed) -> tuple[str, ...]:
    """`value` as a tuple of distinct names, each one of `allowed`."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (tuple, list)) or \
            not all(isinstance(v, str) for v in value):
        raise bad(name, value, f"must be a sequence of names from {', '.join(allowed)}")
    for v in value:
        if v not in allowed:
            raise bad(name, value, f"unknown name {v!r}; expected names from {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise bad(name, value, "a name is given twice")
    return tuple(value)


def instance(name: str, value, cls, optional: bool = False):
    """`value` if it is a `cls` (or None when `optional`)."""
    if not (isinstance(value, cls) or (optional and value is None)):
        where = cls.__module__.removeprefix("quadmppi.")
        what = cls.__name__ if where == cls.__module__ or "." not in where else f"{where}.{cls.__name__}"
        raise bad(name, value, f"must be {'None or ' if optional else ''}a {what}")
    return value


# ---------------------------------------------------------------------------- parameter types


class Params:
    """Base of the frozen parameter dataclasses: `replace`, and TOML in and out.

    A type's fields are checked in its `__post_init__` with the functions above. In a file a
    field is a key; a nested parameter type is a table (`[observer]`), a tuple of them an array
    of tables (`[[gusts]]`), None is an absent key. `from_dict` refuses unknown and missing keys,
    and every error is a ValueError naming the file, the table, the field, the value and what is
    allowed. `load(save(x)) == x` exactly (floats are written with `repr`)."""

    def replace(self, **changes):
        return dataclasses.replace(self, **changes)

    # -- dicts
    def to_dict(self) -> dict:
        """The fields as TOML-ready values (None fields left out)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if v is None:
                if f.default is not None:  # TOML has no null: "none" stands for None where the default is not
                    out[f.name] = NONE
                continue
            out[f.name] = _plain(v)
        return out

    @classmethod
    def from_dict(cls, table, source: str = "", section: str = ""):
        """`cls` from a dict of its fields (nested types from tables); see the class docstring."""
        where = f"{source}: " if source else ""
        if not isinstance(table, dict):
            raise _Placed(f"{where}{section or cls.__name__} = {_short(table)}: must be a table")
        prefix = f"{section}." if section else ""
        fields = {f.name: f for f in dataclasses.fields(cls)}
        for key in table:
            if key not in fields:
                raise _Placed(f"{where}{prefix}{key}: unknown field of {cls.__name__}; expected one of "
                                 f"{', '.join(fields)}")
        hints = _hints(cls)
        kw = {}
        for key, v in table.items():
            nested, many = _nested(hints.get(key))
            if nested is not None and isinstance(v, dict) and not many:
                kw[key] = nested.from_dict(v, source, prefix + key)
            elif nested is not None and many and isinstance(v, list) and all(isinstance(x, dict) for x in v):
                kw[key] = tuple(nested.from_dict(x, source, f"{prefix}{key}[{i}]") for i, x in enumerate(v))
            elif v == NONE and _optional(hints.get(key)):
                kw[key] = None
            else:
                kw[key] = _tuples(v)
        missing = [n for n, f in fields.items() if n not in kw and f.default is dataclasses.MISSING
                   and f.default_factory is dataclasses.MISSING and f.init]
        if missing:
            raise _Placed(f"{where}{prefix}{missing[0]}: missing; {cls.__name__} needs {', '.join(missing)}")
        try:
            return cls(**kw)
        except _Placed:
            raise
        except FieldError as exc:
            raise _Placed(f"{where}{prefix}{exc.field}{exc.detail}") from None
        except (TypeError, ValueError, OverflowError) as exc:
            raise _Placed(f"{where}{prefix}{exc}") from None

    # -- TOML
    def to_toml(self) -> str:
        """The TOML text of `to_dict()`."""
        return "\n".join(_toml_lines(self.to_dict(), "")).strip("\n") + "\n"

    @classmethod
    def from_toml(cls, text: str, source: str = "<string>"):
        """`cls` from TOML text; invalid TOML or a bad field is a ValueError naming `source`."""
        import tomllib

        if not isinstance(text, str):
            raise ValueError(f"{source}: must be TOML text, got {type(text).__name__}")
        try:
            table = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{source}: not valid TOML ({exc})") from None
        return cls.from_dict(table, source)

    def save(self, path) -> None:
        """Write `to_toml()` to `path` whole (a temporary name, then a rename)."""
        from .io import write_text

        write_text(path, self.to_toml())

    @classmethod
    def load(cls, path):
        """`cls` from the TOML file at `path` (at most `MAX_FILE` bytes; `tomlfile.read`)."""
        from . import tomlfile

        return cls.from_dict(tomlfile.read(path, f"{cls.__name__} file"), str(path))


class _Placed(ValueError):
    """An error of `Params.from_dict` that already names its file and table."""


MAX_FILE = 1 << 20  # bytes: the largest parameter file read (a real one is a few kB)


NONE = "none"  # in a file, None of a field whose default is not None (TOML has no null)


def _optional(hint) -> bool:
    import types
    import typing

    return typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in typing.get_args(hint)


def _short(v) -> str:
    r = repr(v)
    return r if len(r) <= 80 else r[:77] + "..."


def _plain(v):
    if isinstance(v, Params):
        return v.to_dict()
    if isinstance(v, (tuple, list)):
        return [_plain(x) for x in v]
    if type(v).__module__ == "numpy":
        return v.item() if hasattr(v, "item") and getattr(v, "ndim", 0) == 0 else [_plain(x) for x in v]
    return v


def _tuples(v):
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def _hints(cls) -> dict:
    import typing

    try:
        return typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - a hint that does not resolve: no nested types
        return {}


def _nested(hint):
    """(the Params type inside `hint`, whether `hint` is a tuple of them) or (None, False)."""
    import typing

    if hint is None:
        return None, False
    if isinstance(hint, type) and issubclass(hint, Params):
        return hint, False
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        inner = [a for a in args if a is not Ellipsis]
        if len(inner) == 1 and isinstance(inner[0], type) and issubclass(inner[0], Params):
            return inner[0], True
        return None, False
    for a in args:  # X | None
        if isinstance(a, type) and issubclass(a, Params):
            return a, False
    return None, False


def _toml_lines(d: dict, prefix: str) -> list[str]:
    from .tomlfile import value

    lines = [f"{_key(k)} = {value(v)}" for k, v in d.items() if not _is_table(v)]
    for k, v in d.items():
        name = f"{prefix}{_key(k)}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", *_toml_lines(v, name + ".")]
        elif _is_table(v):
            for item in v:
                lines += ["", f"[[{name}]]", *_toml_lines(item, name + ".")]
    return lines


def _is_table(v) -> bool:
    return isinstance(v, dict) or (isinstance(v, list) and len(v) > 0 and all(isinstance(x, dict) for x in v))


def _key(k: str) -> str:
    import re

    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else '"' + k.replace("\\", "\\\\").replace('"', '\\"') + '"'
