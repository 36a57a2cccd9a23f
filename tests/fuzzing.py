"""Hypothesis strategies and checks for the loaders' property tests (tests/test_properties.py)
and their fuzz at scale (benchmarks/fuzz.py, which puts tests/ on sys.path).

A `Loader` is one file format: how a valid value is drawn (`valid`), written (`dump`), read from
text (`parse`) and from a file (`loads`: every public function that reads the format), and when
two values are the same. The contract checked (issue #13, item 2; docs in DESIGN.md "Errors"):

- a valid value round-trips exactly: ``parse(dump(x)) == x`` and the same through a file;
- a mutation of its file (`mutations`: a field replaced by NaN / inf / a wrong type / a negative,
  zero, huge or tiny number / a table; a key removed or unknown; a table replaced by a scalar;
  the text truncated or spliced; random bytes; random text; a 100 MB file; an empty file, a
  directory, a missing path) is either still valid (a loader may accept e.g. a value still in
  range, or a missing key with a default) or a ValueError whose message names the file and,
  for a field mutation, the field (its table path, in order) — never another exception.

`check_valid` and `check_mutation` return None or the text of a failure, and count every
outcome in `TALLY[loader name]` (`OUTCOMES`), so that a test can assert and the benchmark can
report. Nothing here writes outside a private temporary directory (`workdir()`).
"""
from __future__ import annotations

import atexit
import dataclasses
import math
import os
import re
import shutil
import tempfile
import time
import traceback
import typing
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from hypothesis import strategies as st

REPO = Path(__file__).resolve().parent.parent

BIG_FILE = 100 * 2 ** 20  # bytes: the "100 MB file" (sparse: no disk used)
BIG_FILE_SECONDS = 1.0  # a loader refuses it within this (it must not read it)

# outcome -> whether it is a failure
OUTCOMES = {
    "valid": False,  # a valid value read back equal
    "rejected": False,  # a mutation refused with a ValueError naming the file and the field
    "related": False,  # a number in range refused for its relation with another field, which is named
    "accepted": False,  # a mutation that stayed valid (read without error)
    "roundtrip": True,  # a valid value refused, or read back different
    "misnamed": True,  # a ValueError that does not name the file or the mutated field
    "nan_accepted": True,  # a NaN, an inf or an unknown key read without error
    "slow": True,  # the 100 MB file not refused within BIG_FILE_SECONDS
    "other": True,  # another exception than ValueError (a traceback for a user)
    # the CLI
    "exit": True,  # an exit status other than 0 and 2
    "lines": True,  # more than CLI_MAX_LINES lines on stderr
    "traceback": True,  # "Traceback" on stderr
    # the controllers in safe mode (check_command)
    "ok": False,  # a finite command within the limits
    "nan": True,  # a non-finite command
    "limit": True,  # a command beyond the vehicle's limits
    "raised": True,  # an exception out of step()
}
TALLY: dict[str, Counter] = defaultdict(Counter)  # loader name -> outcome -> count (one per reader)
KINDS: dict[str, Counter] = defaultdict(Counter)  # loader name -> mutation kind -> count
# loader name -> bad inputs "generated", and each one's outcome: "refused" (every reader gave a
# ValueError naming it), "accepted" (every reader read it: it stayed valid), "partly" (some did),
# "failed" (a failure of OUTCOMES); the CLI: "generated", "refused" (exit 2)
BAD: dict[str, Counter] = defaultdict(Counter)
FAILURES: list[str] = []


def bad_inputs(what: str = "refused") -> int:
    """Bad inputs so far, all loaders and the CLI: "generated" (every mutation, every argument
    list), or "refused" (a mutation every reader refused with a ValueError naming it; an
    argument list that exited 2)."""
    return sum(c[what] for c in BAD.values())


def failures() -> int:
    return sum(n for c in TALLY.values() for k, n in c.items() if OUTCOMES.get(k, False))


_WORK: Path | None = None


def workdir() -> Path:
    """A private temporary directory for this process (removed at exit)."""
    global _WORK
    if _WORK is None:
        _WORK = Path(tempfile.mkdtemp(prefix="quadmppi-fuzz-"))
        atexit.register(shutil.rmtree, _WORK, True)
    return _WORK


def big_file(suffix: str) -> Path:
    """A 100 MB file (sparse, made once) ending in `suffix`."""
    p = workdir() / f"big{suffix}"
    if not p.exists():
        with open(p, "wb") as f:
            f.truncate(BIG_FILE)
    return p


# ------------------------------------------------------------------------------- TOML writing
def toml_string(s: str) -> str:
    """A TOML basic string (control characters escaped)."""
    out = []
    for ch in s:
        if ch == "\\":
            out.append("\\\\")
        elif ch == '"':
            out.append('\\"')
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _toml_key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else toml_string(k)


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return toml_string(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"{v!r}: not a TOML value")


def toml_text(d: dict) -> str:
    """A TOML document of `d` (nested tables written inline: one line a key)."""
    return "".join(f"{_toml_key(k)} = {toml_value(v)}\n" for k, v in d.items())


# ------------------------------------------------------------------------------------- loaders
@dataclass
class Loader:
    """One format (module docstring). `same(a, b)`: a read-back value equals the written one."""

    name: str
    valid: st.SearchStrategy
    dump: Callable[[Any], str]
    parse: Callable[[str, str], Any]  # (text, source)
    loads: tuple[Callable[[Path], Any], ...]  # each reads a file
    same: Callable[[Any, Any], bool] = lambda a, b: a == b
    suffix: str = ".toml"
    mutate: Callable | None = None  # a strategy of Mutations for a valid value (default: TOML ones)
    required: frozenset = frozenset()  # TOML dotted paths (no indices) whose removal must be refused

    @property
    def source(self) -> str:
        return f"fuzz-{self.name}{self.suffix}"


@dataclass
class Mutation:
    """A bad input: `text` (or `data`, bytes for a file; or `path`, a file as it is), its `kind`,
    and what the error must name: `tokens` in order (a field's table path), else the file only.
    `strict`: it can never be valid (a NaN, an inf, an unknown key)."""

    kind: str
    text: str | None = None
    data: bytes | None = None
    path: Path | None = None
    tokens: tuple[str, ...] = ()
    strict: bool = False
    detail: str = ""
    where: str = ""  # the mutated key, dotted (table path, no indices)
    related: bool = False  # a value in range may break a relation with another field of its table


# -- valid values of the parameter types: defaults and presets, each field perturbed or kept
def _float_near(v: float) -> st.SearchStrategy:
    if v == 0.0:
        return st.one_of(st.just(0.0), st.floats(0.0, 1.0))
    lo, hi = sorted((v * 0.5, v * 2.0))
    return st.one_of(st.just(v), st.floats(lo, hi))


def _near(v, hint=None) -> st.SearchStrategy:
    """Values near `v` of its type (most valid, some not: the caller keeps those the type takes)."""
    from quadmppi.validation import Params

    if isinstance(v, bool):
        return st.booleans()
    if isinstance(v, int):
        return st.integers(max(0, v - 3), max(v + 3, 2 * v))
    if isinstance(v, float):
        return _float_near(v)
    if isinstance(v, str):
        return st.one_of(st.just(v), st.text(max_size=30))
    if isinstance(v, Params):
        return params(type(v), lambda: v)
    if isinstance(v, tuple) and v and all(isinstance(x, float) and not isinstance(x, bool) for x in v):
        return st.tuples(*(_float_near(x) for x in v))
    if v is None and hint is not None and float in typing.get_args(hint):
        return st.one_of(st.none(), st.floats(0.0, 2.0))
    return st.just(v)


def params(cls, *bases: Callable[[], Any]) -> st.SearchStrategy:
    """Valid instances of the Params type `cls`: one of `bases` (default `cls()`), then each field
    in turn perturbed (`_near`), the change kept when the type accepts it."""
    bases = bases or (cls,)
    hints = typing.get_type_hints(cls)

    @st.composite
    def build(draw):
        obj = draw(st.sampled_from(bases))()
        for f in dataclasses.fields(obj):
            if not f.init or not draw(st.booleans()):
                continue
            new = draw(_near(getattr(obj, f.name), hints.get(f.name)))
            try:
                obj = obj.replace(**{f.name: new})
            except ValueError:
                pass
        return obj

    return build()


def params_loader(cls, *bases, name: str | None = None, loads=(), required=()) -> Loader:
    return Loader(name or cls.__name__, params(cls, *bases), lambda x: x.to_toml(), cls.from_toml,
                  loads or (cls.load,), required=frozenset(required))


# -- mutations of a TOML file
NAN_INF = (math.nan, math.inf, -math.inf)
NUMBERS = (-1.0, -1, 0, 0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, 2 ** 63 - 1, -(2 ** 63), 10 ** 30, 0.5, 3)
WRONG = ("", "x", "nan", "1.0", True, False, [], [1.0], [math.nan], [1.0] * 40, {}, {"a": 1.0}, [[1.0]], [{}],
         "\x00", "é" * 100)
UNKNOWN = ("bogus", "not_a_field", "K2", "Mass", "x y", "")


def _leaves(d, path=()):
    """(path, value) of every key and list element below `d` (a path: keys and indices)."""
    if isinstance(d, dict):
        for k, v in d.items():
            yield path + (k,), v
            yield from _leaves(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield path + (i,), v
            yield from _leaves(v, path + (i,))


def _tables(d, path=()):
    """Paths of every table (the document's root included)."""
    if isinstance(d, dict):
        yield path
        for k, v in d.items():
            yield from _tables(v, path + (k,))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            yield from _tables(v, path + (i,))


def tokens(doc: dict, path: tuple) -> tuple[str, ...]:
    """What an error about `path` must name, in order: each key, with ``[i]`` for an item of an
    array of tables (an element of an array of numbers is named by its array)."""
    out: list[str] = []
    node = doc
    for step in path:
        if isinstance(step, int):
            if isinstance(node, list) and step < len(node) and isinstance(node[step], dict) and out:
                out[-1] += f"[{step}]"
            else:
                break
        else:
            out.append(step)
        node = node[step] if isinstance(node, (dict, list)) and (
            isinstance(node, dict) and step in node or isinstance(node, list) and isinstance(step, int)) else None
    return tuple(out)


def _set(doc, path, value):
    node = doc
    for step in path[:-1]:
        node = node[step]
    if value is _DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value


_DELETE = object()


def _copy(d):
    import copy

    return copy.deepcopy(d)


@st.composite
def toml_mutation(draw, loader: Loader, value) -> Mutation:
    import tomllib

    text = loader.dump(value)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError:  # a dump that does not read back: check_valid counts it
        return draw(file_mutation(loader, text))
    leaves = list(_leaves(doc))
    kind = draw(st.sampled_from(("nan", "number", "wrong", "delete", "unknown", "table", "truncate", "splice",
                                 "bytes", "text", "big", "empty", "dir", "missing")
                                if leaves else ("unknown", "truncate", "splice", "bytes", "text", "big", "empty")))

    def dotted(p):
        return ".".join(s for s in p if isinstance(s, str))

    if kind in ("nan", "number", "wrong", "delete", "table"):
        if kind == "table":
            tabled = [(p, v) for p, v in leaves if isinstance(v, (dict, list))]
            if tabled:
                p, _ = draw(st.sampled_from(tabled))
                new = draw(st.sampled_from((1.0, "table", True, 0, math.nan)))
                d = _copy(doc)
                _set(d, p, new)
                return Mutation("table", toml_text(d), tokens=tokens(doc, p), strict=True,
                                detail=f"{p} = {new!r}", where=dotted(p))
            kind = "wrong"
        p, _ = draw(st.sampled_from(leaves))
        if kind == "delete":
            if isinstance(p[-1], int):  # an element: the array one shorter
                kind = "short"
            d = _copy(doc)
            _set(d, p, _DELETE)
            return Mutation(kind, toml_text(d), tokens=tokens(doc, p), detail=f"{p} removed",
                            strict=kind == "delete" and dotted(p) in loader.required, where=dotted(p))
        if kind == "nan":
            values = st.sampled_from(NAN_INF)
        elif kind == "number":  # finite: out of range, or in range (maybe breaking a relation)
            values = st.one_of(st.sampled_from(NUMBERS), st.floats(allow_nan=False, allow_infinity=False),
                               st.integers(-2 ** 64, 2 ** 64))
        else:
            values = st.one_of(st.sampled_from(WRONG), st.text(max_size=10), st.lists(st.floats(), max_size=4))
        new = draw(values)
        d = _copy(doc)
        _set(d, p, new)
        return Mutation(kind, toml_text(d), tokens=tokens(doc, p), detail=f"{p} = {new!r}",
                        strict=kind == "nan", where=dotted(p), related=kind == "number")
    if kind == "unknown":
        tabs = [t for t in _tables(doc)]
        where = draw(st.sampled_from(tabs))
        key = draw(st.one_of(st.sampled_from(UNKNOWN), st.from_regex(r"[a-z_]{1,12}", fullmatch=True)))
        node = doc
        for s in where:
            node = node[s]
        if key in node:
            key = key + "_zz"
        d = _copy(doc)
        _set(d, where + (key,), draw(st.sampled_from((1.0, "x", True, [1.0], {}))))
        return Mutation("unknown", toml_text(d), tokens=tokens(d, where + (key,)), strict=True,
                        detail=f"{where + (key,)} added", where=dotted(where + (key,)))
    return draw(file_mutation(loader, text, kind))


@st.composite
def file_mutation(draw, loader: Loader, text: str, kind: str | None = None) -> Mutation:
    """The text cut short or spliced with junk, random bytes or text, a 100 MB, empty or missing file,
    a directory: the error names the file."""
    kind = kind or draw(st.sampled_from(("truncate", "splice", "bytes", "text", "big", "empty", "dir", "missing")))
    if kind == "truncate":
        k = draw(st.integers(0, max(0, len(text) - 1)))
        return Mutation(kind, text[:k], detail=f"cut at {k} of {len(text)}")
    if kind == "splice":
        k = draw(st.integers(0, len(text)))
        junk = draw(st.one_of(st.text(min_size=1, max_size=8), st.sampled_from(("=", "[", "]]", '"', "\x00", "\n[x",
                                                                               "\ufeff", "= = ="))))
        return Mutation(kind, text[:k] + junk + text[k:], detail=f"{junk!r} at {k}")
    if kind == "bytes":
        return Mutation(kind, data=draw(st.binary(max_size=200)))
    if kind == "text":
        return Mutation(kind, text=draw(st.text(max_size=200)))
    return fixed_mutation(loader, kind)


FIXED = ("big", "empty", "dir", "missing", "bytes")


def fixed_mutation(loader: Loader, kind: str) -> Mutation:
    """One of the FIXED bad files: 100 MB, empty, a directory, a missing path, binary bytes."""
    if kind == "bytes":
        return Mutation("bytes", data=bytes(range(256)) * 4)
    if kind == "empty":
        return Mutation("empty", text="")
    if kind == "big":
        return Mutation("big", path=big_file(loader.suffix), strict=True)
    if kind == "dir":
        p = workdir() / f"adir{loader.suffix}"
        p.mkdir(exist_ok=True)
        return Mutation("dir", path=p, strict=True)
    return Mutation("missing", path=workdir() / f"missing{loader.suffix}", strict=True)


def mutations(loader: Loader) -> st.SearchStrategy:
    """A valid value of `loader`, then one mutation of its file."""
    make = loader.mutate or toml_mutation
    return loader.valid.flatmap(lambda v: make(loader, v))


# ------------------------------------------------------------------------------------- checks
def _count(loader: Loader, outcome: str, detail: str = "") -> str | None:
    TALLY[loader.name][outcome] += 1
    if OUTCOMES[outcome]:
        msg = f"{loader.name}: {outcome}: {detail}"
        FAILURES.append(msg)
        return msg
    return None


def _names(message: str, toks: tuple[str, ...]) -> bool:
    """Whether `message` names `toks` in order (the last one as a whole word)."""
    pos = 0
    for i, t in enumerate(toks):
        if i == len(toks) - 1:
            m = re.compile(r"(?<![A-Za-z0-9_])" + re.escape(t) + r"(?![A-Za-z0-9_])").search(message, pos)
            return m is not None
        j = message.find(t, pos)
        if j < 0:
            return False
        pos = j + len(t)
    return True


def _names_a_field(message: str, table: tuple[str, ...]) -> bool:
    """Whether `message` names some field ``name = value`` of the table `table` (in order)."""
    pos = 0
    for t in table:
        j = message.find(t, pos)
        if j < 0:
            return False
        pos = j + len(t)
    return re.compile(r"(?<![A-Za-z0-9_])[A-Za-z_][A-Za-z0-9_]*(\[\d+\])* = ").search(message, pos) is not None


def _trace(exc: BaseException) -> str:
    return "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=-4))


def check_valid(loader: Loader, value) -> str | None:
    """`value` round-trips exactly through text and through a file, with every loader of the format."""
    text = loader.dump(value)
    try:
        back = loader.parse(text, loader.source)
        if not loader.same(back, value):
            return _count(loader, "roundtrip", f"read back different:\n{text}")
        path = workdir() / loader.source
        path.write_text(text, encoding="utf-8")
        for load in loader.loads:
            back = load(path)
            if not loader.same(back, value):
                return _count(loader, "roundtrip", f"{getattr(load, '__qualname__', load)}: read back different")
    except Exception as exc:  # noqa: BLE001 - counted
        return _count(loader, "roundtrip", f"valid input refused: {exc!r}\n{text}\n{_trace(exc)}")
    return _count(loader, "valid")


def check_mutation(loader: Loader, m: Mutation) -> str | None:
    """One bad input through every reader of the format (module docstring); the first failure."""
    KINDS[loader.name][m.kind] += 1
    BAD[loader.name]["generated"] += 1
    seen = []  # each reader's outcome
    if m.path is not None:
        path = m.path
    else:
        path = workdir() / loader.source
        if m.data is not None:
            path.write_bytes(m.data)
        else:
            path.write_text(m.text, encoding="utf-8", errors="surrogatepass")
    readers: list[tuple[str, Callable[[], Any], str]] = []
    if m.text is not None:
        readers.append(("text", lambda: loader.parse(m.text, loader.source), loader.source))
    readers += [(getattr(ld, "__qualname__", "load"), (lambda ld=ld: ld(path)), str(path)) for ld in loader.loads]
    ld_of = {getattr(ld, "__qualname__", "load"): ld for ld in loader.loads}
    worst = None
    for label, read, source in readers:
        t0 = time.perf_counter()
        try:
            read()
        except ValueError as exc:
            msg = str(exc)
            if m.kind == "big" and time.perf_counter() - t0 > BIG_FILE_SECONDS:
                out = _count(loader, "slow", f"{label}: {time.perf_counter() - t0:.1f} s for a 100 MB file")
            elif Path(source).name not in msg and Path(source).stem not in msg:
                out = _count(loader, "misnamed", f"{label}: {m.kind} {m.detail}: the file is not named: {msg}")
            elif m.tokens and not _names(msg, m.tokens):
                if m.related and _names_a_field(msg, m.tokens[:-1]):
                    out = _count(loader, "related")
                    seen.append("related")
                else:
                    out = _count(loader, "misnamed", f"{label}: {m.kind} {m.detail}: {'.'.join(m.tokens)} "
                                                     f"is not named: {msg}")
            else:
                out = _count(loader, "rejected")
                seen.append("rejected")
        except Exception as exc:  # noqa: BLE001 - counted: the bug this looks for
            out = _count(loader, "other", f"{label}: {m.kind} {m.detail}: {exc!r}\n{_trace(exc)}")
        else:
            strict = m.strict and m.where not in getattr(ld_of.get(label), "ignores", ())
            out = _count(loader, "nan_accepted" if strict else "accepted", f"{label}: {m.kind} {m.detail}")
            seen.append("accepted" if out is None else "failed")
        worst = worst or out
    BAD[loader.name]["failed" if worst is not None else "refused" if "accepted" not in seen
                     else "accepted" if set(seen) == {"accepted"} else "partly"] += 1
    return worst


# ------------------------------------------------------------------------------------- scenes
_coord = st.floats(-50.0, 50.0)
_pos = st.floats(0.01, 5.0)


def _vec(n, elems=_coord):
    return st.lists(elems, min_size=n, max_size=n)


@st.composite
def _motion(draw, pendulum: bool):
    kinds = ["velocity", "path", "sinusoid"] + (["pendulum"] if pendulum else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "velocity":
        return {"type": "velocity", "velocity": draw(_vec(3, st.floats(-5.0, 5.0)))}
    if kind == "sinusoid":
        m = {"type": "sinusoid", "amplitude": draw(_vec(3, st.floats(-3.0, 3.0))),
             "frequency": draw(st.one_of(st.floats(0.0, 2.0), _vec(3, st.floats(0.0, 2.0))))}
        if draw(st.booleans()):
            m["phase"] = draw(st.one_of(st.floats(-3.0, 3.0), _vec(3, st.floats(-3.0, 3.0))))
        return m
    if kind == "path":
        n = draw(st.integers(2, 5))
        dts = draw(st.lists(st.floats(0.1, 5.0), min_size=n - 1, max_size=n - 1))
        times = [0.0]
        for dt in dts:
            times.append(times[-1] + dt)
        pts = draw(st.lists(_vec(3, st.floats(-5.0, 5.0)), min_size=n, max_size=n))
        repeat = draw(st.sampled_from(("hold", "reverse", "loop")))
        if repeat == "loop":
            pts[-1] = list(pts[0])
        return {"type": "path", "times": times, "points": pts, "repeat": repeat}
    m = {"type": "pendulum", "pivot": draw(_vec(3)), "length": draw(_pos), "amplitude": draw(st.floats(0.0, 3.0)),
         "period": draw(st.floats(0.2, 10.0))}
    for k in ("azimuth", "phase"):
        if draw(st.booleans()):
            m[k] = draw(st.floats(-3.0, 3.0))
    return m


@st.composite
def scene_tables(draw) -> dict:
    """A valid scene file as a dict (docs/scenes.md): every obstacle type, motions, windows, a grid."""
    obs: dict = {}
    spheres = []
    for _ in range(draw(st.integers(0, 3))):
        s = {"radius": draw(_pos)}
        if draw(st.booleans()):
            s["motion"] = draw(_motion(pendulum=True))
        if s.get("motion", {}).get("type") != "pendulum":
            s["centre"] = draw(_vec(3))
        spheres.append(s)
    cylinders = []
    for _ in range(draw(st.integers(0, 3))):
        z0 = draw(st.floats(-5.0, 5.0))
        c = {"centre": draw(_vec(2)), "radius": draw(_pos), "z_min": z0, "z_max": z0 + draw(_pos)}
        if draw(st.booleans()):
            c["motion"] = draw(_motion(pendulum=False))
        cylinders.append(c)
    boxes = []
    for _ in range(draw(st.integers(0, 2))):
        b = {"centre": draw(_vec(3)), "half_extents": draw(_vec(3, _pos))}
        if draw(st.booleans()):
            b["yaw"] = draw(st.floats(-3.2, 3.2))
        boxes.append(b)
    walls = []
    for _ in range(draw(st.integers(0, 2))):
        start = draw(_vec(2))
        d = draw(_vec(2, st.floats(1.0, 10.0)))
        end = [start[0] + d[0], start[1] + d[1]]
        z0 = draw(st.floats(-1.0, 1.0))
        z1 = z0 + draw(st.floats(1.0, 5.0))
        w = {"start": start, "end": end, "z_min": z0, "z_max": z1, "thickness": draw(st.floats(0.05, 0.5))}
        L = math.hypot(end[0] - start[0], end[1] - start[1])
        wins = []
        for _ in range(draw(st.integers(0, 2))):
            width = draw(st.floats(0.1, 0.9)) * L
            height = draw(st.floats(0.1, 0.9)) * (z1 - z0)
            wins.append({"offset": width / 2 + draw(st.floats(0.0, 1.0)) * (L - width) * 0.999 + 1e-6,
                         "z": z0 + height / 2 + draw(st.floats(0.0, 1.0)) * (z1 - z0 - height) * 0.999 + 1e-6,
                         "width": width, "height": height})
        if wins:
            w["windows"] = wins
        walls.append(w)
    if spheres:
        obs["sphere"] = spheres
    if cylinders:
        obs["cylinder"] = cylinders
    if boxes:
        obs["box"] = boxes
    if walls:
        obs["wall"] = walls
    if draw(st.booleans()):
        shape = draw(_vec(3, st.integers(1, 6)))
        cells = draw(st.lists(st.tuples(*(st.integers(0, n - 1) for n in shape)).map(list), max_size=10))
        obs["grid"] = {"origin": draw(_vec(3)), "resolution": draw(st.floats(0.05, 1.0)), "shape": shape,
                       "cells": cells, "max_clearance": draw(st.floats(0.1, 3.0))}
    out: dict = {"vehicle_radius": draw(st.floats(0.0, 1.0))}
    if draw(st.booleans()):
        out["name"] = draw(st.text(max_size=20))
    if draw(st.booleans()):
        out["trajectory"] = draw(st.sampled_from(("circle", "line", "eight", "x")))
    if obs:
        out["obstacles"] = obs
    return out


def scenes_valid() -> st.SearchStrategy:
    import quadmppi as qm
    from quadmppi.world import scenes

    built_in = st.sampled_from(scenes.NAMES).map(scenes.get)
    made = scene_tables().map(lambda d: qm.Scene.from_dict(d, "generated"))
    return st.one_of(built_in, made, made, made)


def scene_loader() -> Loader:
    import quadmppi as qm

    def used(scene):  # what the kernels take: a scene that loads must pack
        scene.packed(), scene.moving_packed()
        return scene

    def load(path):
        return used(qm.Scene.load(path))

    def load_scene(path):
        from quadmppi.world import load_scene as ls

        return used(ls(path))

    return Loader("Scene", scenes_valid(), lambda s: s.to_toml(), lambda text, src: used(qm.Scene.from_toml(text, src)),
                  (load, load_scene), same=lambda a, b: a.to_toml() == b.to_toml(),
                  required=frozenset({"obstacles.sphere.radius", "obstacles.cylinder.centre",
                                      "obstacles.cylinder.radius", "obstacles.cylinder.z_max",
                                      "obstacles.box.centre", "obstacles.box.half_extents", "obstacles.wall.start",
                                      "obstacles.wall.end", "obstacles.wall.z_max", "obstacles.grid.origin",
                                      "obstacles.grid.resolution", "obstacles.grid.shape"}))


# ------------------------------------------------------------------------------- waypoint CSVs
@dataclass
class Waypoints:
    """A waypoint CSV: times (None: the timeless form), points (n, 3), yaw (n,) or None, as written."""

    times: list | None
    points: list
    yaw: list | None
    header: bool
    sep: str
    comments: bool

    @property
    def columns(self) -> tuple[str, ...]:
        return (("t",) if self.times is not None else ()) + ("x", "y", "z") + (("yaw",) if self.yaw is not None else ())

    def rows(self) -> list[list[str]]:
        n = len(self.points)
        return [[*([repr(self.times[i])] if self.times is not None else []), *(repr(v) for v in self.points[i]),
                 *([repr(self.yaw[i])] if self.yaw is not None else [])] for i in range(n)]

    def text(self, rows: list[list[str]] | None = None, header: list[str] | None = None) -> str:
        lines = ["# waypoints, generated"] if self.comments else []
        if self.header or self.times is None:
            lines.append(self.sep.join(header if header is not None else self.columns))
        for i, r in enumerate(rows if rows is not None else self.rows()):
            lines.append(self.sep.join(r) + ("  # a comment" if self.comments and i == 1 else ""))
            if self.comments and i == 0:
                lines.append("")
        return "\n".join(lines) + "\n"


@st.composite
def waypoints(draw) -> Waypoints:
    timed = draw(st.booleans()) or draw(st.booleans())
    n = draw(st.integers(2, 10 if timed else 5))
    times = None
    if timed:
        t = [draw(st.floats(-10.0, 10.0))]
        for _ in range(n - 1):
            t.append(t[-1] + draw(st.floats(0.05, 10.0)))
        times = t
    pts = draw(st.lists(_vec(3, st.floats(-100.0, 100.0)), min_size=n, max_size=n))
    yaw = None
    if draw(st.booleans()):
        y = [draw(st.floats(-3.0, 3.0))]
        for _ in range(n - 1):
            y.append(min(6.0, max(-6.0, y[-1] + draw(st.floats(-1.0, 1.0)))))
        yaw = y
    return Waypoints(times, pts, yaw, header=draw(st.booleans()), sep=draw(st.sampled_from((",", ", ", " ", "\t"))),
                     comments=draw(st.booleans()))


def _csv_path(source: str) -> Path:
    return workdir() / source


def _csv_parse(text: str, source: str):
    p = _csv_path(source)
    p.write_text(text, encoding="utf-8")
    return _csv_load(p)


def _csv_load(path: Path):
    from quadmppi.reference.waypoints import WaypointTrajectory, _read_csv

    traj = WaypointTrajectory.from_csv(path)
    with np.errstate(all="ignore"):
        ref = traj.flat(np.linspace(-1.0, traj.period + 1.0, 101))
    if not all(np.isfinite(x).all() for x in ref):
        raise AssertionError(f"{path}: accepted, but its reference is not finite")
    return _read_csv(Path(path)), traj


def _csv_same(back, w: Waypoints) -> bool:
    (t, xyz, yaw), traj = back
    pts = np.array(w.points, dtype=np.float64)
    if (t is None) != (w.times is None) or (yaw is None) != (w.yaw is None):
        return False
    ok = np.array_equal(xyz, pts) and np.array_equal(traj.points, pts)
    if w.times is not None:
        wt = np.array(w.times, dtype=np.float64)
        ok = ok and np.array_equal(t, wt) and np.array_equal(traj.times, wt - wt[0]) and traj.t_offset == wt[0]
    if w.yaw is not None:
        wy = np.array(w.yaw, dtype=np.float64)
        ok = ok and np.array_equal(yaw, wy) and np.array_equal(traj.yaw_points, np.unwrap(wy))
    return bool(ok)


CELL_JUNK = ("nan", "inf", "-inf", "NaN", "abc", "", "1e999", "-1e999", "0x10", "--", "∞", "1.2.3", '"1"', "t", "x",
             "\x00", "1e-400")


@st.composite
def csv_mutation(draw, loader: Loader, w: Waypoints) -> Mutation:
    rows = w.rows()
    lineno = {}  # row index -> line number in the file
    ln = 1 if w.comments else 0
    if w.header or w.times is None:
        ln += 1
    for i in range(len(rows)):
        ln += 1
        lineno[i] = ln
        if w.comments and i == 0:
            ln += 1
    kind = draw(st.sampled_from(("cell", "number", "columns", "order", "degrees", "header", "one row",
                                 "truncate", "splice", "bytes", "text", "big", "empty", "dir", "missing")))
    i = draw(st.integers(0, len(rows) - 1))
    if kind == "cell":
        j = draw(st.integers(0, len(rows[i]) - 1))
        junk = rows[i][j] = draw(st.one_of(st.sampled_from(CELL_JUNK), st.text(max_size=6)))
        # junk that splits the line (a separator, a comment, a line break) or vanishes (empty, with
        # whitespace between columns) may be reported on a later line: then only the file is named
        shifts = any(c in ",#" or c.isspace() or c in "\x1c\x1d\x1e\x85" for c in junk) or not junk
        return Mutation(kind, w.text(rows), tokens=() if shifts else (f"line {lineno[i]}",),
                        detail=f"row {i} col {j} = {junk!r}")
    if kind == "number":
        j = draw(st.integers(0, len(rows[i]) - 1))
        rows[i][j] = repr(draw(st.one_of(st.floats(allow_nan=False, allow_infinity=False),
                                         st.sampled_from((-1e308, 1e308, 1e300, -0.0, 1e-320)))))
        return Mutation(kind, w.text(rows), detail=f"row {i} col {j} = {rows[i][j]}")
    if kind == "columns":
        if draw(st.booleans()) and len(rows[i]) > 1:
            del rows[i][draw(st.integers(0, len(rows[i]) - 1))]
        else:
            rows[i].append(draw(st.sampled_from(("0.0", "1", "-2.5"))))
        first_data = i == 0 and not (w.header or w.times is None)
        return Mutation(kind, w.text(rows), tokens=() if first_data else (f"line {lineno[i]}",),
                        strict=True, detail=f"row {i} has {len(rows[i])} columns")
    if kind == "order" and w.times is not None and len(rows) >= 2:
        k = draw(st.integers(1, len(rows) - 1))
        rows[k][0] = rows[k - 1][0] if draw(st.booleans()) else repr(w.times[k - 1] - draw(st.floats(0.0, 5.0)))
        return Mutation(kind, w.text(rows), tokens=(f"line {lineno[k]}",), strict=True,
                        detail=f"row {k} t = {rows[k][0]}")
    if kind == "degrees" and w.yaw is not None:
        rows[i][-1] = repr(draw(st.sampled_from((90.0, -90.0, 180.0, 270.0, 359.0, 45.0 * 7))))
        return Mutation(kind, w.text(rows), tokens=("yaw",), strict=True, detail=f"row {i} yaw = {rows[i][-1]}")
    if kind == "header":
        head = draw(st.lists(st.sampled_from(("t", "x", "y", "z", "yaw", "T", "X", "time", "psi", "w")), min_size=1,
                             max_size=6))
        return Mutation(kind, w.text(header=head) if (w.header or w.times is None) else w.text(),
                        detail=f"header {head}")
    if kind == "one row":
        return Mutation(kind, w.text(rows[:1]), strict=True)
    if kind in ("order", "degrees"):
        kind = "truncate"
    return draw(file_mutation(loader, w.text(), kind))


def csv_loader() -> Loader:
    return Loader("waypoint CSV", waypoints(), lambda w: w.text(), _csv_parse, (_csv_load,), same=_csv_same,
                  suffix=".csv", mutate=csv_mutation)


# ------------------------------------------------------------------------------------ all of them
def _plant_loads():
    from quadmppi.sim import faults
    from quadmppi.sim.plant import PlantParams

    return (PlantParams.load, faults.load)


def _vehicle_file_loads():
    from quadmppi.bridge.airframe import Airframe
    from quadmppi.sitl.px4 import read_vehicle_file

    def sitl_side(path):
        vehicle, motors, _ = read_vehicle_file(path)
        return vehicle, motors

    # what the simulated vehicle does not use (the flight controller's side): returned as unused, not read
    sitl_side.ignores = ("thrust_map.battery_compensation", "thrust_map.voltage_reference",
                         "thrust_map.max_compensation")

    return (Airframe.load, sitl_side)


def _airframe_same(back, a) -> bool:
    if isinstance(back, tuple):  # the SITL side: the vehicle and its motor curve
        vehicle, motors = back
        m = a.thrust_map
        return vehicle == a.vehicle and (motors.rotor_thrust_max, motors.thr_mdl_fac, motors.rotors) == (
            m.rotor_thrust_max, m.thr_mdl_fac, m.rotors)
    return back == a


def loaders() -> list[Loader]:
    """Every format quadmppi reads (issue #13, item 2): configs, plant and faults, scenes,
    trajectory CSVs, vehicle files, and each parameter type's own TOML."""
    import quadmppi as qm
    from quadmppi.baselines.mpc import MPCParams
    from quadmppi.baselines.se3 import SE3Gains
    from quadmppi.bridge.airframe import Airframe
    from quadmppi.bridge.offboard import BridgeConfig
    from quadmppi.bridge.thrust import ThrustMap
    from quadmppi.mppi.observer import ObserverParams
    from quadmppi.planning.params import GuideParams
    from quadmppi.sim import faults
    from quadmppi.sim.battery import Battery
    from quadmppi.sim.estimator import EstimatorParams
    from quadmppi.sim.plant import PlantParams
    from quadmppi.sim.wind import Dryden, Gust
    from quadmppi.sitl.px4 import MotorCurve
    from quadmppi.sitl.vehicle import SitlParams
    from quadmppi.experiments.spec import SweepSpec

    presets = [lambda n=n: faults.get(n) for n in faults.NAMES]
    vf = params_loader(Airframe, Airframe, Airframe.default, name="vehicle file (Airframe)",
                       loads=_vehicle_file_loads())
    vf.same = _airframe_same
    return [
        params_loader(qm.MPPIConfig, qm.MPPIConfig, qm.MPPIConfig.paper),
        params_loader(qm.VehicleParams, qm.VehicleParams.paper_sim, qm.VehicleParams.paper_real),
        params_loader(ObserverParams),
        params_loader(GuideParams),
        params_loader(PlantParams, *presets, name="PlantParams (fault file)", loads=_plant_loads(),
                      required=("gusts.start", "gusts.length", "gusts.amplitude")),
        params_loader(Dryden),
        params_loader(Gust, lambda: Gust(start=2.0, length=0.5, amplitude=(4.0, 0.0, -1.0), hold=0.5),
                      required=("start", "length", "amplitude")),
        params_loader(Battery),
        params_loader(EstimatorParams),
        params_loader(SE3Gains, SE3Gains, SE3Gains.plain),
        params_loader(MPCParams),
        params_loader(SitlParams),
        params_loader(MotorCurve),
        vf,
        params_loader(ThrustMap),
        params_loader(BridgeConfig),
        params_loader(SweepSpec, SweepSpec, lambda: SweepSpec.load(REPO / "configs" / "table3_seeds.toml"),
                      lambda: SweepSpec.load(REPO / "configs" / "tune_all.toml"), name="SweepSpec (sweep and tune spec)"),
        scene_loader(),
        csv_loader(),
    ]


# ------------------------------------------------------------------------------------------ CLI
class Reached(BaseException):
    """Raised by the CLI fuzz's stubs of the heavy entry points: the arguments were accepted and a
    flight (a sweep, a server) would start here (a BaseException: no `except Exception` eats it)."""


def _reach(*args, **kwargs):
    raise Reached()


class _FakeController:
    """Stands for a controller in the CLI fuzz: built in microseconds, flies nothing."""

    kind = "mppi"

    def __init__(self, vehicle=None, config=None, scene=None, **kwargs) -> None:
        import quadmppi as qm

        self.vehicle = vehicle if vehicle is not None else qm.VehicleParams.paper_sim()
        self.config = config if isinstance(config, qm.MPPIConfig) else qm.MPPIConfig()
        self.scene = scene
        self.name = self.kind
        self.disturbance = None


class _FakeMPC(_FakeController):
    kind = "mpc"


class _FakeSE3(_FakeController):
    kind = "se3"

    def __init__(self, vehicle=None, gains=None, **kwargs) -> None:
        super().__init__(vehicle)


class _NoLoad:
    def __init__(self, n) -> None:
        self.n = n

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass


# what the stubs replace: (module, attribute, stand-in); every flight, sweep and server the CLI
# starts, the busy processes of --cpu-load, and numba's global thread count (--threads)
def _stub_table():
    import numba

    return [
        ("quadmppi", "MPPIController", _FakeController), ("quadmppi", "MPCController", _FakeMPC),
        ("quadmppi", "SE3Controller", _FakeSE3), ("quadmppi.sim", "fly", _reach),
        ("quadmppi.cli", "_CpuLoad", _NoLoad), ("quadmppi.experiments.obstacles", "run_scene", _reach),
        ("quadmppi.experiments.faults", "fly_fault", _reach), ("quadmppi.experiments.timing", "time_iteration", _reach),
        ("quadmppi.sitl", "SitlServer", _reach), ("quadmppi.bridge", "MavlinkLink", _reach),
        ("quadmppi.experiments.backends", "LocalPool", _reach), ("quadmppi.experiments.backends", "RayBackend", _reach),
        (numba, "set_num_threads", lambda n: None),
    ]


class cli_stubs:
    """A `with` block in which `quadmppi.cli.main` validates its arguments for real but starts no
    flight (`Reached` instead), in `workdir()` with the run checkpoints there too."""

    def __enter__(self):
        import importlib

        self._saved = []
        for mod, attr, new in _stub_table():
            m = importlib.import_module(mod) if isinstance(mod, str) else mod
            self._saved.append((m, attr, getattr(m, attr)))
            setattr(m, attr, new)
        self._cwd = os.getcwd()
        self._env = os.environ.get("XDG_CACHE_HOME")
        os.environ["XDG_CACHE_HOME"] = str(workdir() / "cache")
        os.chdir(workdir())
        return self

    def __exit__(self, *exc) -> None:
        for m, attr, old in reversed(self._saved):
            setattr(m, attr, old)
        os.chdir(self._cwd)
        if self._env is None:
            os.environ.pop("XDG_CACHE_HOME", None)
        else:
            os.environ["XDG_CACHE_HOME"] = self._env


_CLI_FILES: dict[str, str] | None = None


def cli_files() -> dict[str, str]:
    """Files in workdir() for the CLI's file arguments, valid and not: name -> relative path."""
    global _CLI_FILES
    if _CLI_FILES is not None:
        return _CLI_FILES
    import quadmppi as qm
    from quadmppi.bridge.airframe import Airframe
    from quadmppi.sim import faults
    from quadmppi.world import scenes

    w = workdir()
    files = {
        "ok.csv": "t,x,y,z\n0,0,0,1\n2,1,0,1\n4,1,1,1.5\n",
        "closed.csv": "t,x,y,z\n0,0,0,1\n2,1,0,1\n4,1,1,1\n6,0,0,1\n",
        "timeless.csv": "x,y,z,yaw\n0,0,1,0\n2,0,1,0.5\n2,2,1,1\n",
        "long.csv": "t,x,y,z\n0,0,0,1\n10000000,1,0,1\n",
        "bad.csv": "t,x,y,z\n0,0,0,1\n1,oops,0,1\n",
        "cfg.toml": qm.MPPIConfig().replace(K=64, seed=3).to_toml(),
        "bad.toml": "K = -1\nlam = nan\n",
        "scene.toml": scenes.get("pillar").to_toml(),
        "fault.toml": faults.dumps(faults.get("wind"), "windy"),
        "vehicle.toml": Airframe.default().to_toml(),
        "garbage.toml": "\x00\x01[[[",
        "sweep.toml": 'controllers = ["se3"]\ntrajectories = ["circle"]\nloops = 0.1\n',
        "tune.toml": 'trajectories = ["circle"]\nloops = 0.1\n[tune]\ntrials = 2\n[[tune.param]]\nname = "lam"\n',
    }
    for name, text in files.items():
        (w / name).write_text(text, encoding="utf-8")
    (w / "binary.csv").write_bytes(bytes(range(256)))
    big_file(".toml"), big_file(".csv")
    _CLI_FILES = {**{n: n for n in files}, "binary.csv": "binary.csv", "big.toml": "big.toml", "big.csv": "big.csv",
                  "missing.toml": "missing.toml", "missing.csv": "missing.csv", "dir.toml": "cache"}
    return _CLI_FILES


GARBAGE = ("", "-1", "0", "1", "3", "nan", "inf", "-inf", "1e309", "1e-320", "abc", "--", "-", "-x", "é", "x" * 300,
           "1,2", "1,2,3", "nan,0,0", "0,0,0", "127.0.0.1:0", ":99999", "host:", "0x10", "10000000000", "2.5",
           "circle", "pillar", "wind", "mppi", "default", "a.toml", "a.csv", "\t", " 1 ")


def _action_values(name: str, action) -> st.SearchStrategy:
    """Values for one argparse action: what it takes (its choices, names, numbers, files) and garbage."""
    from quadmppi.cli import CONFIGS, TRAJECTORIES
    from quadmppi.sim.faults import NAMES as FAULTS
    from quadmppi.world import scenes

    f = cli_files()
    dest = action.dest
    pool: list[str] = []
    if action.choices:
        pool += [str(c) for c in action.choices]
    if isinstance(action.default, list):
        pool += [",".join(action.default), action.default[0], ",".join(action.default[::-1]) + ",nosuch"]
    pool += {
        "trajectory": [*TRAJECTORIES, f["ok.csv"], f["closed.csv"], f["timeless.csv"], f["long.csv"], f["bad.csv"],
                       f["binary.csv"], f["big.csv"], f["missing.csv"]],
        "config": [*CONFIGS, f["cfg.toml"], f["bad.toml"], f["garbage.toml"], f["big.toml"], f["missing.toml"],
                   f["dir.toml"], f["scene.toml"]],
        "scene": [*scenes.NAMES, f["scene.toml"], f["bad.toml"], f["garbage.toml"], f["big.toml"], f["missing.toml"],
                  f["cfg.toml"]],
        "fault": [*FAULTS, f["fault.toml"], f["bad.toml"], f["garbage.toml"], f["big.toml"], f["missing.toml"],
                  f["vehicle.toml"]],
        "vehicle": [f["vehicle.toml"], f["bad.toml"], f["garbage.toml"], f["big.toml"], f["missing.toml"],
                    f["fault.toml"], f["dir.toml"]],
        "spec": [f["sweep.toml"], f["tune.toml"], f["bad.toml"], f["garbage.toml"], f["big.toml"], f["missing.toml"],
                 f["dir.toml"], f["cfg.toml"], f["scene.toml"]],
        "connect": ["udpin://0.0.0.0:14540", "udp://:0", "serial:///dev/null"],
        "at": ["0,0,0", "1,2,3.5", "1,2", "nan,0,0", "1e400,0,0"],
        "offboard": ["127.0.0.1:14540", ":0", "localhost:65536"], "gcs": ["127.0.0.1:14550", "x:1"],
        "ports": ["0,0", "14580,18570", "1,2,3", "70000,1"],
    }.get(dest, [])
    pool += {"faults": [*FAULTS[:3], f["fault.toml"], f["bad.toml"], f["missing.toml"]]}.get(dest, [])
    if dest in ("K", "N", "loops", "seed", "cpu_load", "iterations", "threads"):
        pool += ["1", "2", "8", "64", "0", "-3", "1000000000", "99999999999999999999", "1.5"]
    if action.type is float:
        pool += ["1", "0.5", "9.5", "-2", "0", "nan", "inf", "1e308", "-0"]
    text = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="/\x00"), max_size=12)
    return st.one_of(st.sampled_from(pool or ["1"]), st.sampled_from(pool or ["1"]), st.sampled_from(GARBAGE), text)


@st.composite
def cli_argv(draw) -> list[str]:
    """An argument list for `quadmppi`: a real subcommand (mostly) and its positionals, some of its
    options (the parser's own, introspected) with values good and bad, sometimes a stray token."""
    import argparse

    from quadmppi.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    argv: list[str] = []
    if draw(st.integers(0, 30)) == 0:
        argv.append(draw(st.sampled_from(("--version", "-h", "--help", "--nosuch"))))
    command = draw(st.one_of(st.sampled_from(sorted(sub.choices)), st.sampled_from(sorted(sub.choices)),
                             st.sampled_from(sorted(sub.choices)), st.sampled_from(("", "fy", "FLY", "-v"))))
    argv.append(command)
    sp = sub.choices.get(command)
    if sp is None:
        return argv
    positional = [a for a in sp._actions if not a.option_strings]
    options = [a for a in sp._actions if a.option_strings and not isinstance(a, argparse._HelpAction)]
    for a in positional:
        if draw(st.integers(0, 9)):
            argv.append(draw(_action_values(command, a)))
    for a in draw(st.lists(st.sampled_from(options), max_size=5)) if options else []:
        argv.append(draw(st.sampled_from(a.option_strings)))
        if a.nargs == 0:
            continue
        n = draw(st.integers(1, 3)) if a.nargs in ("+", "*") else 1
        if draw(st.integers(0, 15)) == 0:
            n = 0  # the value left out
        argv += [draw(_action_values(command, a)) for _ in range(n)]
    if draw(st.integers(0, 12)) == 0:
        argv.insert(draw(st.integers(1, len(argv))), draw(st.sampled_from(("-h", "--nosuch", "extra", "--", "-1"))))
    return argv


CLI_CODES = (0, 2)  # what `main` may end with on any argument list (Reached: accepted, a run would start)
CLI_MAX_LINES = 3


def check_cli(argv: list[str]) -> str | None:
    """`main(argv)` in-process under `cli_stubs`: exit 0 or 2 (or Reached), <= 3 lines on stderr,
    no traceback; counted in TALLY["CLI"] as valid (Reached), rejected (2), accepted (0) or a failure."""
    import contextlib
    import io

    from quadmppi.cli import main

    err, out = io.StringIO(), io.StringIO()
    code: Any
    tb = ""
    with cli_stubs(), contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except Reached:
            code = "reached"
        except BaseException as exc:  # noqa: BLE001 - counted: the bug this looks for
            code = "exception"
            tb = _trace(exc)
    KINDS["CLI"][argv[0] if argv else ""] += 1
    BAD["CLI"]["generated"] += 1
    text = err.getvalue()
    lines = text.strip("\n").splitlines()
    where = f"quadmppi {' '.join(repr(a) for a in argv)}"
    if code == "exception":
        TALLY["CLI"]["other"] += 1
        FAILURES.append(f"CLI: other: {where}\n{tb}")
        return FAILURES[-1]
    bad = ("traceback" if "Traceback" in text else "lines" if len(lines) > CLI_MAX_LINES
           else "exit" if code not in CLI_CODES and code != "reached" else None)
    if bad is not None:
        TALLY["CLI"][bad] += 1
        FAILURES.append(f"CLI: {bad}: {where}: exit {code}, {len(lines)} lines on stderr:\n{text}")
        return FAILURES[-1]
    TALLY["CLI"]["valid" if code == "reached" else "rejected" if code == 2 else "accepted"] += 1
    BAD["CLI"]["refused"] += code == 2
    return None


# ---------------------------------------------------------------------- controllers, hostile states
SPECIAL = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e6, -1e6, 1e300, -1e300, 1e-300, 100.0, -100.0)
_entry = st.one_of(st.sampled_from(SPECIAL), st.floats(allow_nan=True, allow_infinity=True), st.floats(-10.0, 10.0))


def _hostile_vec(n):
    return st.one_of(st.lists(_entry, min_size=n, max_size=n), st.lists(st.floats(-5.0, 5.0), min_size=n, max_size=n))


def hostile_states(start) -> st.SearchStrategy:
    """13-vectors: NaN / inf entries, zero, tiny, huge and non-unit quaternions, upside down,
    1e6 m, 100 rad/s, and near-`start` states between them (the controller must recover)."""
    quat = st.one_of(st.just([0.0, 0.0, 0.0, 0.0]), st.just([0.0, 1.0, 0.0, 0.0]), st.just([1e-9, 0.0, 0.0, 0.0]),
                     st.just([1e200, 1e200, 0.0, 0.0]), st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
                     st.lists(_entry, min_size=4, max_size=4))
    wild = st.builds(lambda p, q, v, w: np.array([*p, *q, *v, *w], dtype=np.float64),
                     _hostile_vec(3), quat, _hostile_vec(3), _hostile_vec(3))
    near = st.lists(st.floats(-0.2, 0.2), min_size=13, max_size=13).map(
        lambda d: np.asarray(start, dtype=np.float64) + np.array(d) * np.r_[np.ones(3), np.zeros(4), np.ones(6)])
    return st.one_of(wild, wild, wild, near)


def hostile_controllers(K: int = 64):
    """name -> (controller with safe_mode=True, its vehicle): MPPI (K rollouts, N = 8), SE(3), MPC."""
    import quadmppi as qm

    veh = qm.VehicleParams.paper_sim()
    return {"mppi": qm.MPPIController(veh, qm.MPPIConfig().replace(K=K, N=8), safe_mode=True),
            "se3": qm.SE3Controller(veh, safe_mode=True), "mpc": qm.MPCController(veh, safe_mode=True)}


def check_command(name: str, ctrl, t: float, state, trajectory) -> str | None:
    """One `step` in safe mode: counted in TALLY[f"controller {name}"] as "ok" or "nan" (a non-finite
    command), "limit" (thrust outside [4 t_min, 4 t_max], |ω_x|, |ω_y| > ω_xy,max or |ω_z| > ω_z,max)
    or "raised" (an exception out of `step`); and its status under `f"status {status}"`."""
    veh = ctrl.vehicle
    key = f"controller {name}"
    try:
        with np.errstate(all="ignore"):
            cmd = ctrl.step(t, state, trajectory)
    except Exception as exc:  # noqa: BLE001 - counted: never in safe mode
        TALLY[key]["raised"] += 1
        FAILURES.append(f"{key}: raised on {np.asarray(state).tolist()}: {exc!r}\n{_trace(exc)}")
        return FAILURES[-1]
    TALLY[key][f"status {getattr(cmd, 'status', '?')}"] += 1
    u = cmd.as_array()
    if not np.all(np.isfinite(u)):
        TALLY[key]["nan"] += 1
        FAILURES.append(f"{key}: command {u.tolist()} on {np.asarray(state).tolist()}")
        return FAILURES[-1]
    w = np.asarray(cmd.body_rates)
    if not (veh.thrust_min <= cmd.thrust <= veh.thrust_max and np.all(np.abs(w[:2]) <= veh.omega_xy_max)
            and abs(w[2]) <= veh.omega_z_max):
        TALLY[key]["limit"] += 1
        FAILURES.append(f"{key}: command {u.tolist()} beyond the limits on {np.asarray(state).tolist()}")
        return FAILURES[-1]
    TALLY[key]["ok"] += 1
    return None
