"""Numba's disk cache, keyed on the package's source.

Numba keys a cached kernel on its own source file's timestamp only. A kernel that inlines
functions from another module (the rollout kernel inlines `mppi/cost.py`, `world/field.py`,
`model/dynamics.py`) would load stale machine code after an edit of one of those modules. So
quadmppi points Numba's cache at a directory named by a hash of the source a kernel can see: every
module that defines a kernel (`njit`, `jit`, `cuda.jit`, `vectorize`) and every package module it
imports (whose functions and constants a kernel can inline). An edit there gives a new directory,
and so a fresh compile; an edit elsewhere (the CLI, the experiments, the bridge) keeps the cache,
since no kernel can reach that code.

Where: `<package>/__pycache__/numba-<hash>` when the package directory is writable (a source
checkout), else `~/.cache/quadmppi/numba-<hash>` (an installed package). Older `numba-*`
siblings are removed. A user's own `NUMBA_CACHE_DIR` is respected and left as it is.
This must run before any `@njit(cache=True)` function is defined: `quadmppi/__init__.py`
calls `configure()` first.

Processes that share the cache compile a kernel once between them: `compile_once` takes an
exclusive lock on a file beside the cache before compiling, and a process that waited for it
finds the machine code on disk and loads it (the rollout kernel takes ~1–2 min to compile, and
the sweep's worker processes or the test run's two workers would otherwise all compile it).

The process that holds the lock does not compile the kernel itself: a child process compiles
it into the cache, and every process, that one included, runs the machine code loaded from
the cache. Code compiled in the running process gives other last bits than the same code
loaded from the cache (up to 1.4e-6 relative in the rollout kernel's float32 costs:
benchmarks/RESULTS.md), so a seeded run on a cold cache would differ from the runs after it.
"""
from __future__ import annotations

import ast
import hashlib
import os
import re
import shutil
from contextlib import contextmanager
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


_KERNEL = re.compile(r"\b(njit|cuda\.jit|vectorize|guvectorize)\b|@(numba\.)?jit\b")


def _imported(path: Path, root: Path) -> set[Path]:
    """The package modules that `path` imports (relative imports: `from .x import y`)."""
    try:
        tree = ast.parse(path.read_text(encoding="utf-8"))
    except (SyntaxError, UnicodeDecodeError):
        return set()
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level > 0:
            base = path.parent
            for _ in range(node.level - 1):
                base = base.parent
            target = base.joinpath(*node.module.split(".")) if node.module else base
            candidates = [target.with_suffix(".py"), target / "__init__.py", *(target / f"{a.name}.py" for a in node.names)]
            out |= {c for c in candidates if c.is_file() and c.is_relative_to(root)}
    return out


def kernel_sources(root: Path = PACKAGE) -> list[Path]:
    """The modules under `root` that define a kernel, and the package modules they import."""
    files = [p for p in root.rglob("*.py") if "__pycache__" not in p.parts]
    kernels = {p for p in files if _KERNEL.search(p.read_text(encoding="utf-8", errors="replace"))}
    seen = set(kernels)
    for p in kernels:
        seen |= _imported(p, root)
    return sorted(seen)


def hash_files(root: Path, paths) -> str:
    """sha256 (16 hex digits) of the files `paths` under `root`: relative path and content."""
    h = hashlib.sha256()
    for path in sorted(paths):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(path.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def source_hash(root: Path = PACKAGE) -> str:
    """`hash_files` of `kernel_sources(root)`."""
    return hash_files(root, kernel_sources(root))


def cache_dir(root: Path = PACKAGE) -> Path:
    """The cache directory for the source under `root` (module docstring)."""
    name = f"numba-{source_hash(root)}"
    local = root / "__pycache__"
    try:
        local.mkdir(exist_ok=True)
        if os.access(local, os.W_OK):
            return local / name
    except OSError:
        pass
    return Path.home() / ".cache" / "quadmppi" / name


def configure(root: Path = PACKAGE) -> Path | None:
    """Point Numba's cache at `cache_dir(root)` (unless NUMBA_CACHE_DIR is set); prune older ones."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return None
    from numba.core import config

    target = cache_dir(root)
    try:
        target.mkdir(parents=True, exist_ok=True)
        for old in target.parent.glob("numba-*"):
            if old != target and old.is_dir():
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        return None  # an unwritable home as well: Numba's own default stands
    config.CACHE_DIR = str(target)
    return target


def prefer_wide_vectors() -> bool:
    """Let LLVM vectorise with 512-bit registers on a CPU with AVX-512; True when it was set.

    LLVM's tuning for AVX-512 cores prefers 256-bit vectors (the frequency drop of 512-bit code
    on the first AVX-512 parts). The rollout kernel is pure vector arithmetic across rollouts,
    and 512-bit vectors run it about 1.3× faster on the machines measured (benchmarks/RESULTS.md,
    issue #15). So, unless the user chose features (NUMBA_CPU_FEATURES or NUMBA_CPU_NAME: theirs
    stand) or Numba has compiled already in this process (too late: left as it is), the host's
    features are given to Numba with the 256-bit preference removed. It applies to the whole
    process's Numba code; the cache keys on the features, so no stale code is loaded."""
    if os.environ.get("NUMBA_CPU_FEATURES") or os.environ.get("NUMBA_CPU_NAME"):
        return False
    import llvmlite.binding as ll
    from numba.core import config, registry

    if config.CPU_FEATURES is not None or "_toplevel_target_context" in registry.cpu_target.__dict__:
        return False
    features = ll.get_host_cpu_features().flatten()
    if "+avx512f" not in features.split(","):
        return False
    config.CPU_FEATURES = features + ",-prefer-256-bit"
    return True


@contextmanager
def compile_lock(name: str):
    """An exclusive lock `name`.lock in Numba's cache directory, shared by every process that uses
    it (flock: released when the holder exits, however it exits). Where no lock can be taken (no
    cache directory, no fcntl, a read-only place) it holds nothing: compiling twice is only slower."""
    from numba.core import config

    try:
        import fcntl

        if not config.CACHE_DIR:  # Numba's own default (beside each module): no shared place
            raise OSError("no cache directory")
        f = open(Path(config.CACHE_DIR) / f"{name}.lock", "a")
    except (ImportError, OSError, TypeError):
        yield
        return
    try:
        try:
            fcntl.flock(f, fcntl.LOCK_EX)
        except OSError:
            pass
        yield
    finally:
        f.close()  # releases the lock


def compile_once(dispatcher, *args) -> str:
    """Give this process `dispatcher`'s specialisation for the types of `args` (as a call would
    type them), holding the `compile_lock` of that specialisation: of the processes sharing the
    cache, one has it compiled, the others load what it saved (while another specialisation,
    say the other precision, compiles beside it). Returns "present" (this process had it),
    "loaded" (from the cache) or "compiled": by a child process into the cache, then loaded
    (module docstring), or here where that cannot be done (no cache, no child process)."""
    if not hasattr(dispatcher, "typeof_pyval"):  # a plain function (a test's or a profiler's wrapper)
        return "present"
    sig = tuple(dispatcher.typeof_pyval(a) for a in args)
    if sig in dispatcher.overloads:
        return "present"
    name = f"{dispatcher.py_func.__module__}.{dispatcher.py_func.__qualname__}"
    key = hashlib.sha256(str(sig).encode()).hexdigest()[:12]  # one lock per specialisation
    with compile_lock(f"{name}-{key}"):
        if _load(dispatcher, sig):
            return "loaded"
        if not (_compile_in_child(dispatcher, sig) and _load(dispatcher, sig)):
            dispatcher.compile(sig)
        return "compiled"


def _load(dispatcher, sig) -> bool:
    """Add the specialisation `sig` from the disk cache, as a call's cache hit does; False
    when the cache does not hold it."""
    cache = getattr(dispatcher, "_cache", None)
    try:
        cres = cache.load_overload(sig, dispatcher.targetctx)
    except Exception:  # noqa: BLE001 (no cache, an unreadable entry: the caller compiles)
        return False
    if cres is None:
        return False
    dispatcher.targetctx.insert_user_function(cres.entry_point, cres.fndesc, [cres.library])
    dispatcher.add_overload(cres)
    hits = getattr(dispatcher, "_cache_hits", None)  # what `dispatcher.stats` reports
    if hits is not None:
        hits[sig] += 1
    return True


_CHILD = """
import importlib, pickle, sys
paths, module, name, sig = pickle.load(sys.stdin.buffer)
sys.path[:0] = [p for p in paths if p not in sys.path]
getattr(importlib.import_module(module), name).compile(sig)
"""


def _compile_in_child(dispatcher, sig) -> bool:
    """Compile `sig` of `dispatcher` (a module-level function with a disk cache) in a child
    Python, which saves it to the cache; whether that child succeeded."""
    import pickle
    import subprocess
    import sys

    from numba.core.caching import NullCache

    f = dispatcher.py_func
    if isinstance(getattr(dispatcher, "_cache", None), NullCache) or "<locals>" in f.__qualname__:
        return False
    try:
        payload = pickle.dumps((sys.path, f.__module__, f.__qualname__, sig))
        done = subprocess.run([sys.executable, "-c", _CHILD], input=payload, capture_output=True, timeout=1800)
    except (OSError, pickle.PicklingError, subprocess.SubprocessError):
        return False
    return done.returncode == 0


def python_of(f):
    """The Python function of a Numba dispatcher (f itself under NUMBA_DISABLE_JIT, where `njit`
    returns the function): for views of a buffer made in Python, with the layout the kernels use."""
    return getattr(f, "py_func", f)
