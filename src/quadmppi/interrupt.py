"""Stopping a command cleanly: SIGTERM as an exception, and a hold on both signals while results are written.

SIGINT already raises KeyboardInterrupt in the main thread. `sigterm_raises()` makes SIGTERM raise
`Terminated` there too, so that `finally` blocks run (progress bars close, temporary files are
removed, busy processes stop, the bridge hands the vehicle back) and the `quadmppi` command
can exit 143 with one line instead of dying mid-write. Inside `holding()`, a command calls
`hold()` once its runs are done and it starts writing its result files: from then on both
signals wait until the block ends, so that an interrupt never leaves half of a result set (a
second signal stops at once; the file being written is then removed, `io.atomic_path`).

    with sigterm_raises(), holding():   # what the CLI's main does around a command
        ...fly...                       # Ctrl-C / SIGTERM: KeyboardInterrupt / Terminated here
        hold()
        ...write the results...         # a signal now is raised when the block ends

Both do nothing outside the main thread (Python delivers signals to it only) and leave a signal
that the caller ignores (SIG_IGN, e.g. under nohup) ignored.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Iterator

__all__ = ["Terminated", "hold", "holding", "sigterm_raises"]


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM while `sigterm_raises()` is active.

    A KeyboardInterrupt, so that whatever stops cleanly on Ctrl-C stops the same way on SIGTERM;
    catch Terminated first where the two must be told apart."""


def _exception(signum: int) -> type[KeyboardInterrupt]:
    return Terminated if signum == signal.SIGTERM else KeyboardInterrupt


def _raise_terminated(signum, frame):  # noqa: ARG001
    raise Terminated()


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _restore(sig: int, handler) -> None:
    signal.signal(sig, handler if handler is not None else signal.SIG_DFL)


@contextmanager
def sigterm_raises() -> Iterator[None]:
    """While the block runs, SIGTERM raises `Terminated` in the main thread; the previous handler
    is restored after."""
    if not _main_thread():
        yield
        return
    before = signal.getsignal(signal.SIGTERM)
    if before is signal.SIG_IGN:
        yield
        return
    signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        _restore(signal.SIGTERM, before)


class _Scope:
    def __init__(self) -> None:
        self.pending: list[int] = []
        self.before: dict = {}

    def handler(self, signum, frame):  # noqa: ARG002
        if self.pending:  # asked twice: stop now
            raise _exception(signum)()
        self.pending.append(signum)

    def release(self) -> None:
        for sig, handler in self.before.items():
            _restore(sig, handler)
        self.before = {}


_SCOPES: list[_Scope] = []


@contextmanager
def holding(what: str = "the results were written") -> Iterator[None]:
    """The block within which `hold()` holds SIGINT and SIGTERM: a signal held is raised when the
    block ends (KeyboardInterrupt or `Terminated`, with the text "after <what>"), unless the block
    raised already; the previous handlers are restored then."""
    scope = _Scope()
    _SCOPES.append(scope)
    try:
        yield
    finally:
        _SCOPES.remove(scope)
        scope.release()
    if scope.pending:
        raise _exception(scope.pending[0])(f"after {what}")


def hold() -> None:
    """From now to the end of the innermost `holding()` block, SIGINT and SIGTERM wait (a second
    one is raised at once). Nothing outside such a block, or outside the main thread; a signal
    the caller ignores (SIG_IGN) stays ignored."""
    if not _SCOPES or not _main_thread():
        return
    scope = _SCOPES[-1]
    for sig in (signal.SIGINT, signal.SIGTERM):
        if sig in scope.before:
            continue
        handler = signal.getsignal(sig)
        if handler is signal.SIG_IGN:
            continue
        scope.before[sig] = handler
        signal.signal(sig, scope.handler)
