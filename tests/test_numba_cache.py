"""The Numba disk cache is keyed on the package's source: an edit of a module that a cached kernel
inlines from never runs stale code (issue #13, item 6)."""
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from quadmppi import _numba_cache
from quadmppi._numba_cache import cache_dir, configure, source_hash


def _tree(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_source_hash_follows_the_kernels_and_what_they_import_only(tmp_path):
    root = _tree(tmp_path / "pkg", {"k.py": "from numba import njit\nfrom .sub.b import y\n\n@njit(cache=True)\ndef f():\n    return y\n",
                                    "sub/b.py": "y = 2\n", "cli.py": "from .k import f\n"})
    h0 = source_hash(root)
    assert source_hash(root) == h0
    (root / "__pycache__").mkdir()
    (root / "__pycache__" / "junk.py").write_text("z = 3\n")  # caches are not source
    (root / "notes.txt").write_text("not python\n")
    (root / "cli.py").write_text("from .k import f\nprint(f())\n")  # no kernel can reach it
    assert source_hash(root) == h0
    (root / "sub" / "b.py").write_text("y = 3\n")  # a constant the kernel inlines
    assert source_hash(root) != h0
    (root / "sub" / "b.py").write_text("y = 2\n")
    assert source_hash(root) == h0
    (root / "c.py").write_text("from numba import njit\n")  # a new kernel module
    assert source_hash(root) != h0


def test_configure_points_numba_at_the_hashed_directory_and_prunes_old_ones(tmp_path, monkeypatch):
    from numba.core import config

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(config, "CACHE_DIR", config.CACHE_DIR)  # restored after the test
    root = _tree(tmp_path / "pkg", {"a.py": "import numba  # njit\nx = 1\n"})
    first = configure(root)
    assert first == root / "__pycache__" / f"numba-{source_hash(root)}" and first.is_dir()
    assert config.CACHE_DIR == str(first)
    (root / "a.py").write_text("import numba  # njit\nx = 2\n")
    second = configure(root)
    assert second != first and second.is_dir() and not first.exists()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    assert configure(root) is None and config.CACHE_DIR == str(second)  # the user's own setting stands


def test_the_package_kernels_cache_under_the_source_hash():
    from quadmppi.mppi.kernels import rollout_costs

    if os.environ.get("NUMBA_CACHE_DIR"):
        pytest.skip("NUMBA_CACHE_DIR is set in this environment: the user's cache directory is used as it is")
    assert Path(rollout_costs._cache._cache_path).is_relative_to(cache_dir(_numba_cache.PACKAGE))


def test_an_edit_of_an_inlined_module_is_compiled_anew(tmp_path):
    """Numba alone keys a kernel on its own file: editing the module it inlines from ran stale code."""
    pkg = _tree(tmp_path / "stalepkg", {
        "__init__.py": "",
        "b.py": "from numba import njit\n\n@njit(inline='always')\ndef f():\n    return 1\n",
        "a.py": "from numba import njit\nfrom .b import f\n\n@njit(cache=True)\ndef g():\n    return f()\n",
    })
    script = textwrap.dedent(f"""
        import os, sys
        os.environ.pop("NUMBA_CACHE_DIR", None)
        sys.path.insert(0, {str(tmp_path)!r})
        from quadmppi._numba_cache import configure
        from pathlib import Path
        configure(Path({str(pkg)!r}))
        from stalepkg.a import g
        print(g())
    """)

    def run() -> str:
        env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=120)
        assert out.returncode == 0, out.stderr
        return out.stdout.strip()

    assert run() == "1"
    assert run() == "1"  # from the cache
    (pkg / "b.py").write_text("from numba import njit\n\n@njit(inline='always')\ndef f():\n    return 2\n")
    assert run() == "2"  # a.py unchanged: Numba alone would load g from its cache and print 1


def test_the_package_hash_covers_the_inlined_modules_and_not_the_cli():
    names = {p.relative_to(_numba_cache.PACKAGE).as_posix() for p in _numba_cache.kernel_sources()}
    assert {"mppi/kernels.py", "mppi/cost.py", "model/dynamics.py", "world/field.py", "vehicle.py"} <= names
    assert "cli.py" not in names and "experiments/table3.py" not in names


def test_processes_sharing_the_cache_compile_a_kernel_once(tmp_path):
    """Three processes start together on a cold cache and `compile_once` the same kernel: one
    has it compiled (by a child process, into the cache), the others wait for the lock and load
    its machine code; all three run the code loaded from the cache (a hit each, no process
    compiles in itself: a miss). Without the lock each would compile it. Another specialisation
    of the same kernel takes another lock."""
    mod = _tree(tmp_path / "lockpkg", {
        "__init__.py": "",
        "k.py": "from numba import njit\n\n@njit(cache=True)\ndef k(a):\n"
                "    s = 0.0\n    for i in range(a.shape[0]):\n        s += a[i] ** 1.5\n    return s\n",
    })
    script = textwrap.dedent(f"""
        import sys, time
        sys.path.insert(0, {str(tmp_path)!r})
        import numpy as np
        from quadmppi._numba_cache import compile_once
        from lockpkg.k import k
        time.sleep(max(0.0, {{start}} - time.time()))
        a = np.arange(4.0)
        first = compile_once(k, a)
        again = compile_once(k, a)  # this process has it now: nothing more
        print(k.stats.cache_hits.get((k.typeof_pyval(a),), 0), k.stats.cache_misses.get((k.typeof_pyval(a),), 0),
              k(a), first, again)
        compile_once(k, np.arange(4))  # another specialisation: a lock of its own
    """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    import time

    start = time.time() + 4.0  # after the imports of all three
    procs = [subprocess.Popen([sys.executable, "-c", script.replace("{start}", repr(start))], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=env) for _ in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    rows = [o[0].split() for o in outs]
    hits = sorted(int(r[0]) for r in rows)
    misses = sorted(int(r[1]) for r in rows)
    assert misses == [0, 0, 0] and hits == [1, 1, 1], rows
    assert sorted(r[3] for r in rows) == ["compiled", "loaded", "loaded"] and {r[4] for r in rows} == {"present"}, rows
    assert {float(r[2]) for r in rows} == {sum(i ** 1.5 for i in range(4))}
    # one lock per specialisation, so that the float32 and float64 kernels compile side by side
    assert len(list((tmp_path / "cache").glob("lockpkg.k.k-*.lock"))) == 2
