"""Where a sweep's runs fly: a local process pool or a Ray cluster, behind one small interface.

    with backend("local", workers=2) as b:       # or backend("ray", address="auto")
        for i, result in b.map(fn, items):        # results as they finish, with their index
            ...

`fn` is a module-level function of one picklable argument. Either backend calls it in a
separate process with Numba limited to one thread (`worker_threads`): the runs, not the
threads inside one, are what is parallel, and a seeded run gives the same numbers whatever
its worker (the kernels load from the same on-disk cache, `quadmppi._numba_cache`). An
exception inside a run is returned, not raised, as a `RunFailed` record with the run's index,
so that the caller can say which run failed.

On Ctrl-C / SIGTERM the caller's KeyboardInterrupt propagates out of `map`; leaving the `with`
block then stops the busy workers (the pool is terminated; Ray tasks are cancelled and a Ray
instance started here is shut down).
"""
from __future__ import annotations

import os
import traceback
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator, Sequence

BACKENDS = ("local", "ray")


@dataclass(frozen=True)
class RunFailed:
    """What a run that raised returns: `index` of its item, `text` the exception's first line,
    `trace` the traceback (plain data: it pickles back to the parent whatever the exception was)."""

    index: int
    text: str
    trace: str = ""


def worker_threads(threads: int = 1) -> None:
    """In a worker: Numba's thread count, and SIGINT ignored (the parent stops the workers)."""
    import signal

    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread of the worker (Ray's executors may differ)
        pass
    import numba

    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))


def _call(payload):
    """(index, result or RunFailed) of fn(item), in a worker."""
    index, fn, item, threads = payload
    worker_threads(threads)
    try:
        return index, fn(item)
    except Exception as exc:  # noqa: BLE001 - reported to the parent with the run's index
        text = f"{type(exc).__name__}: {exc}".splitlines()[0]
        return index, RunFailed(index, text, traceback.format_exc())


class LocalPool:
    """A pool of `workers` spawned processes (spawn, not fork: Numba's threading layers and a
    forked parent's threads do not mix)."""

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self._pool = None

    def __enter__(self) -> "LocalPool":
        import multiprocessing as mp

        self._pool = mp.get_context("spawn").Pool(self.workers, initializer=worker_threads)
        return self

    def map(self, fn: Callable, items: Sequence) -> Iterator[tuple[int, object]]:
        payloads = [(i, fn, item, 1) for i, item in enumerate(items)]
        yield from self._pool.imap_unordered(_call, payloads)

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self._pool.close()
        else:
            self._pool.terminate()  # busy workers stop now
        self._pool.join()


class RayBackend:
    """Ray tasks of one CPU each on the cluster at `address` ("auto": the running one, e.g. a
    `ray start --head` on this machine), or on a local Ray instance started here when `address`
    is None and none is running. `workers` caps the tasks in flight (default: the cluster's CPUs)."""

    name = "ray"

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        self.address, self.workers = address, workers
        self._started = False
        self._ray = None
        self._pending: list = []

    def __enter__(self) -> "RayBackend":
        try:
            import ray
        except ImportError:
            raise ValueError("--ray: Ray is not installed (pip install 'quadmppi[ray]')") from None
        self._ray = ray
        kw = {"include_dashboard": False, "logging_level": "warning", "log_to_driver": False}
        if self.address is not None:
            if not _listening(self.address):  # ray.init would retry a dead address for minutes
                raise ValueError(f"--ray {self.address}: no Ray cluster there (nothing listens on that port)")
            try:
                ray.init(address=self.address, **kw)
            except ConnectionError as exc:
                raise ValueError(f"--ray {self.address}: no Ray cluster there ({str(exc).splitlines()[0]})") from None
        else:
            running = _running_cluster()
            if running is not None:
                ray.init(address=running, **kw)
            else:  # none running: a local instance of our own
                ray.init(num_cpus=self.workers or os.cpu_count(), **kw)
                self._started = True
        if self.workers is None:
            self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        return self

    def map(self, fn: Callable, items: Sequence) -> Iterator[tuple[int, object]]:
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=0)(_call)
        todo = list(enumerate(items))[::-1]
        self._pending = []
        while todo or self._pending:
            while todo and len(self._pending) < self.workers:
                i, item = todo.pop()
                self._pending.append(task.remote((i, fn, item, 1)))
            done, self._pending = ray.wait(self._pending, num_returns=1)
            yield ray.get(done[0])

    def __exit__(self, exc_type, exc, tb) -> None:
        ray = self._ray
        if ray is None:
            return
        for ref in self._pending:  # an interrupt: the tasks under way stop
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished
                pass
        self._pending = []
        ray.shutdown()  # disconnects from a running cluster; stops the instance started here


def _listening(address: str, timeout: float = 3.0) -> bool:
    """Whether something accepts TCP connections at "host:port" (a ray:// client address is
    left to Ray)."""
    import socket

    if "://" in address:
        return True
    host, _, port = address.rpartition(":")
    try:
        with socket.create_connection((host or "127.0.0.1", int(port)), timeout=timeout):
            return True
    except (OSError, ValueError):
        return False


def _running_cluster() -> str | None:
    """The address of the Ray cluster running here (`RAY_ADDRESS`, else the one `ray start` last
    recorded) when something listens there, else None."""
    try:
        from ray._private.services import canonicalize_bootstrap_address
    except ImportError:  # another Ray: its own discovery
        return "auto"
    try:
        address = canonicalize_bootstrap_address("auto")
    except (ConnectionError, ValueError):
        return None
    return address if address and _listening(address) else None


@contextmanager
def backend(name: str = "local", workers: int | None = None, address: str | None = None):
    """The backend `name` ("local" or "ray"), entered."""
    if name == "local":
        b = LocalPool(workers)
    elif name == "ray":
        b = RayBackend(address, workers)
    else:
        raise ValueError(f"backend = {name!r}: expected one of {', '.join(BACKENDS)}")
    with b:
        yield b
