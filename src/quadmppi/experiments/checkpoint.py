"""Checkpoints of a multi-run command's finished runs, so that `--resume` does not fly them again.

A `RunStore` is one directory per command invocation *kind*: its name is a key over what
determines the results (`run_key`: the command, its result-determining arguments, the content of
any file they name, the package's version and the hash of its whole source, and the versions of
Python, NumPy and Numba). Each finished run is kept there under its name as up to three files,
each written whole (temporary name, then rename): `<name>.npz` (its FlightLog), `<name>.arrays.npz`
(other arrays the final output needs) and `<name>.json` (its record), the JSON last: a run is done
when its JSON is there. The experiments take a store (`store=`) and ask it before each run.

Where: `$XDG_CACHE_HOME/quadmppi/runs/<key>/` (default `~/.cache/quadmppi/runs/<key>/`): per user,
outside the output folders (which are not part of the key: a resumed command may write elsewhere)
and where a user expects disposable data. The command removes its directory once its results are
written; directories left by runs never resumed are removed after 30 days untouched.
"""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable, Iterable

from ..io import atomic_path

PACKAGE = Path(__file__).resolve().parent.parent
STALE_AFTER_S = 30 * 86400.0  # a checkpoint directory untouched this long is removed


def root() -> Path:
    """`$XDG_CACHE_HOME/quadmppi/runs` (XDG_CACHE_HOME default ~/.cache)."""
    base = os.environ.get("XDG_CACHE_HOME") or ""
    return (Path(base) if os.path.isabs(base) else Path.home() / ".cache") / "quadmppi" / "runs"


def source_hash(package: Path = PACKAGE) -> str:
    """sha256 (16 hex digits) of every file of the package (its modules and data, e.g. the built-in
    scenes): relative path and content. Any edit gives another key (a result made by other code
    is not resumed)."""
    from .._numba_cache import hash_files

    return hash_files(package, [p for p in package.rglob("*")
                                if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"])


def _with_files(value: Any) -> Any:
    """`value` as plain data, each string naming an existing file paired with the file's sha256."""
    from ..provenance import plain, sha256_file

    if isinstance(value, (list, tuple)):
        return [_with_files(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _with_files(v) for k, v in value.items()}
    if isinstance(value, (str, os.PathLike)) and os.path.isfile(value):
        return {"file": os.fspath(value), "sha256": sha256_file(value)}
    return plain(value)


def run_key(command: str, arguments: dict) -> str:
    """The key (16 hex digits) of a command's results: `command`, `arguments` (with the content of
    the files they name), quadmppi's version and source hash, Python's, NumPy's and Numba's versions."""
    import platform

    import numba
    import numpy as np

    from ..provenance import version

    text = json.dumps({"command": command, "arguments": _with_files(arguments), "quadmppi": version(),
                       "source": source_hash(), "python": platform.python_version(), "numpy": np.__version__,
                       "numba": numba.__version__}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class RunStore:
    """Finished runs in `directory` (module docstring). With `resume` False what is there is
    never read (a run flown again overwrites it); `on_resume(done, total)` is called once by
    `begin` when `resume` is True."""

    def __init__(self, directory: str | os.PathLike, resume: bool = False,
                 on_resume: Callable[[int, int], None] | None = None) -> None:
        self.directory = Path(directory)
        self.resume = bool(resume)
        self.on_resume = on_resume
        self.loaded = 0  # runs taken from the store instead of flown

    @classmethod
    def for_command(cls, command: str, arguments: dict, resume: bool = False, on_resume=None,
                    base: str | os.PathLike | None = None) -> "RunStore":
        """The store of `command` with these result-determining `arguments` under `root()` (or `base`);
        checkpoint directories there untouched for 30 days are removed."""
        base = Path(base) if base is not None else root()
        _prune(base)
        return cls(base / run_key(command, arguments), resume=resume, on_resume=on_resume)

    def _file(self, name: str, suffix: str) -> Path:
        if not name or "/" in name or name.startswith("."):
            raise ValueError(f"run name {name!r}: must be a plain, non-hidden file name")
        return self.directory / f"{name}{suffix}"

    def done(self, name: str) -> bool:
        """Whether run `name` is checkpointed and `resume` is on."""
        return self.resume and self._file(name, ".json").is_file()

    def has_arrays(self, name: str) -> bool:
        """Whether run `name` was checkpointed with arrays (`put(arrays=...)`)."""
        return self._file(name, ".arrays.npz").is_file()

    def begin(self, names: Iterable[str]) -> int:
        """Announce the runs of the command; returns how many are already done (0 without resume)."""
        names = list(names)
        done = sum(self.done(n) for n in names)
        if self.resume and self.on_resume is not None:
            self.on_resume(done, len(names))
        return done

    def put(self, name: str, record: dict, log=None, arrays: dict | None = None) -> None:
        """Checkpoint run `name`: its FlightLog and other arrays (optional), then its JSON record."""
        self.directory.mkdir(parents=True, exist_ok=True)
        if log is not None:
            log.save(self._file(name, ".npz"))
        if arrays is not None:
            import numpy as np

            with atomic_path(self._file(name, ".arrays.npz")) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        else:
            self._file(name, ".arrays.npz").unlink(missing_ok=True)
        with atomic_path(self._file(name, ".json")) as tmp:
            tmp.write_text(json.dumps(record))  # NaN and inf as JSON's extensions: read back exactly

    def get(self, name: str, log: bool = False, arrays: bool = False):
        """(record, FlightLog or None, arrays dict or None) of a checkpointed run."""
        record = json.loads(self._file(name, ".json").read_text())
        lg = ar = None
        if log:
            from ..sim.flight import FlightLog

            lg = FlightLog.load(self._file(name, ".npz"))
        if arrays:
            import numpy as np

            with np.load(self._file(name, ".arrays.npz"), allow_pickle=False) as z:
                ar = {k: z[k] for k in z.files}
        self.loaded += 1
        return record, lg, ar

    def remove(self) -> None:
        """Delete the directory (the command's results are written)."""
        shutil.rmtree(self.directory, ignore_errors=True)


def _prune(base: Path) -> None:
    try:
        entries = list(base.iterdir())
    except OSError:
        return
    now = time.time()
    for d in entries:
        try:
            if d.is_dir() and now - d.stat().st_mtime > STALE_AFTER_S:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def resume_note(directory: Path) -> Callable[[int, int], None]:
    """The `on_resume` of the CLI: one note on stderr."""

    def note(done: int, total: int) -> None:
        if done:
            text = f"resuming: {done} of {total} runs already done"
        else:
            text = f"nothing to resume: no finished run of this command in {directory}; flying all {total}"
        sys.stderr.write(f"quadmppi: note: {text}\n")

    return note
