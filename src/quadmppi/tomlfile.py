"""The one TOML mechanism for parameter files (faults, bridge vehicle files): read a file, build a
frozen dataclass from a table (its `__post_init__` validates; an unknown key or a bad value is a
ValueError naming the file, the table, the field and what is allowed), and write fields back."""
from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path


def read(path: str | Path, what: str) -> dict:
    """The TOML file at `path` as a dict; a missing, unreadable or invalid file is a ValueError."""
    from .validation import MAX_FILE

    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE:
            raise ValueError(f"{p}: {size} bytes: a {what} must be at most {MAX_FILE} bytes")
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ValueError(f"{p}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{p}: cannot read the {what} ({exc})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{p}: not valid TOML ({exc})") from None


def toml_to_field(v):
    """TOML arrays become tuples (the dataclasses hold tuples)."""
    return tuple(v) if isinstance(v, list) else v


def build(cls, table, section: str, source: str, base=None, extra: tuple[str, ...] = (),
          exclude: tuple[str, ...] = ()):
    """`cls(**table)` (or `dataclasses.replace(base, **table)`), every key checked against the
    fields of `cls` less `exclude`; keys in `extra` are allowed and left to the caller."""
    if not isinstance(table, dict):
        raise ValueError(f"{source}: {section} = {table!r}: must be a table")
    allowed = [f.name for f in dataclasses.fields(cls) if f.name not in exclude]
    for key in table:
        if key not in allowed and key not in extra:
            raise ValueError(f"{source}: {section}.{key}: unknown field; expected one of "
                             f"{', '.join(allowed + list(extra))}")
    kw = {k: toml_to_field(v) for k, v in table.items() if k not in extra}
    try:
        return dataclasses.replace(base, **kw) if base is not None else cls(**kw)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{source}: {section}.{exc}") from None


def string(s: str) -> str:
    """A TOML basic string: backslash, quote and the control characters TOML forbids raw escaped."""
    return '"' + "".join("\\\\" if c == "\\" else '\\"' if c == '"' else
                         f"\\u{ord(c):04x}" if ord(c) < 0x20 or ord(c) == 0x7F else c for c in s) + '"'


def value(v) -> str:
    """A TOML literal of a bool, number, string or sequence."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return string(v)
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(value(x) for x in v) + "]"
    raise ValueError(f"{v!r}: cannot be written as TOML")


def table(name: str, obj, default=None, exclude: tuple[str, ...] = ()) -> list[str]:
    """`[name]` and the fields of `obj` that are set and differ from `default` (all set ones
    without a default); no lines when none is left."""
    rows = [f"{f.name} = {value(getattr(obj, f.name))}" for f in dataclasses.fields(obj)
            if f.name not in exclude and getattr(obj, f.name) is not None
            if default is None or getattr(obj, f.name) != getattr(default, f.name)]
    return ["", f"[{name}]", *rows] if rows else []
