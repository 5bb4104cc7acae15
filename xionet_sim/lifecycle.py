"""One process-lifecycle policy for every worker pool (generator processes, DataLoader workers).

The parent owns interruption; workers never outlive it:

* Parent side, :func:`supervised`: while a block runs in the main thread, SIGTERM and SIGHUP
  raise :class:`Terminated` (a ``BaseException``, like ``KeyboardInterrupt``), so ``finally``
  blocks run, pools are terminated and temporary files removed; the first SIGINT raises
  ``KeyboardInterrupt`` as usual. A second signal while that clean-up runs kills the workers
  registered with the block (SIGKILL) and exits at once (``os._exit``, status 128 + signal).
* Start-up, :func:`spawning`: SIGINT is blocked in the calling thread while worker processes
  are created. Children inherit the mask, so a Ctrl-C that lands while they import (before
  any of their code can react) reaches only the parent. In the parent, a supervised signal
  arriving meanwhile (another thread may take it: Python runs handlers in the main thread
  whatever its mask) is held until the block ends and then raised, so a worker is never
  left half-started with its start-up data unsent.
* Worker side, :func:`worker_init` (the pool's initializer / ``worker_init_fn``): SIGINT is
  ignored (the parent decides), SIGTERM and SIGHUP take their default action (the process
  dies at once), the kernel is asked to SIGKILL the worker when its parent dies (Linux
  ``prctl(PR_SET_PDEATHSIG)``), and a daemon thread polls ``os.getppid()`` as a portable
  second check (``PARENT_POLL_S``). The default action matters for forked workers: they
  inherit the parent's Python handler, which runs only once the main thread is back in the
  interpreter. A worker blocked in native code (a lock, an OpenMP barrier) never is, so
  ``Pool.terminate`` waited for it forever (a ``make demo`` that hung after its last score).
* :func:`fork_pool`: a ``multiprocessing`` pool of forked workers under this policy.
* :func:`stop_pool`: terminate the workers, shut the executor down (queued work dropped, its
  queues' semaphores released, so the resource tracker has nothing left to clean and exits
  with the parent).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator

PARENT_POLL_S = 0.5
"""How often a worker checks that its parent is alive, s."""
STOP_TIMEOUT_S = 5.0
"""How long :func:`stop_pool` waits for terminated workers before killing them, s."""
PR_SET_PDEATHSIG = 1
"""``linux/prctl.h``."""

_HANDLED = tuple(s for s in (getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None)) if s is not None)


class Terminated(BaseException):
    """SIGTERM or SIGHUP reached a supervised block (not an ``Exception``: nothing swallows it)."""

    def __init__(self, signum: int):
        self.signum = int(signum)
        super().__init__(f"terminated by {signal.Signals(signum).name}")


# ---- worker side ------------------------------------------------------------------------------

def worker_init(parent_pid: int | None = None) -> None:
    """First thing a worker runs: ignore SIGINT, die of SIGTERM and with the parent (prctl + polling)."""
    parent = int(parent_pid) if parent_pid is not None else os.getppid()
    with contextlib.suppress(ValueError, OSError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for s in _HANDLED:
            if signal.getsignal(s) is not signal.SIG_IGN:  # nohup's choice stays
                signal.signal(s, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})  # ignored now: a pending one is dropped
    _set_parent_death_signal(signal.SIGKILL if hasattr(signal, "SIGKILL") else signal.SIGTERM)
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="xionet-parent-watch", daemon=True).start()


def _set_parent_death_signal(sig: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)


def fork_pool(processes: int):
    """``multiprocessing.Pool`` of ``processes`` forked workers that start with :func:`worker_init`
    (fork, where the work is a closure over state the children only read, e.g. trained models)."""
    import multiprocessing

    return multiprocessing.get_context("fork").Pool(processes, initializer=worker_init, initargs=(os.getpid(),))


def torch_worker_init(worker_id: int) -> None:
    """``worker_init_fn`` for torch DataLoaders: :func:`worker_init` with the worker's parent."""
    worker_init()


# ---- parent side ------------------------------------------------------------------------------

class _Held:
    """Signals held by supervised handlers while workers are being started (main thread only)."""

    depth = 0
    signum: int | None = None


@contextlib.contextmanager
def spawning() -> Iterator[None]:
    """Start worker processes inside this block (see the module doc): SIGINT blocked in this
    thread, so the children start with it blocked; supervised signals held until the end."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    masked = hasattr(signal, "pthread_sigmask")
    if masked:
        # the resource tracker's own start-up unblocks SIGINT when it ends: start it first
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    _Held.depth += 1
    try:
        yield
    finally:
        if masked:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
        _Held.depth -= 1
        if _Held.depth == 0 and _Held.signum is not None:
            signum, _Held.signum = _Held.signum, None
            handler = signal.getsignal(signum)
            if callable(handler):
                handler(signum, None)  # raises now that no worker is half-started


class _Supervisor:
    def __init__(self, kill: Callable[[], None] | None):
        self.kill = kill
        self.fired = False

    def handler(self, signum, frame):
        if self.fired:  # the second signal: no more clean-up
            if self.kill is not None:
                with contextlib.suppress(BaseException):
                    self.kill()
            os._exit(128 + signum)
        if _Held.depth:
            _Held.signum = _Held.signum or signum  # raised when the workers have started
            return
        self.fired = True
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(signum)


@contextlib.contextmanager
def supervised(kill: Callable[[], None] | None = None) -> Iterator[None]:
    """Parent-side signal policy for the duration of the block (a no-op outside the main thread).

    ``kill`` is called (best effort) before an immediate exit on a second signal: it should
    SIGKILL the block's workers. Previous handlers are restored on exit, so blocks nest.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    sup = _Supervisor(kill)
    signums = (signal.SIGINT, *_HANDLED)
    old = {s: signal.getsignal(s) for s in signums}
    outer = [h.__self__ for h in old.values() if isinstance(getattr(h, "__self__", None), _Supervisor)]
    if outer:
        sup.fired = outer[0].fired  # already cleaning up: the next signal exits at once
    for s in signums:
        if old[s] is signal.SIG_IGN:
            continue  # e.g. nohup: a signal the caller chose to ignore stays ignored
        signal.signal(s, sup.handler)
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h if h is not None else signal.SIG_DFL)
        if outer and sup.fired:
            outer[0].fired = True  # the enclosing block is in clean-up too: its next signal exits at once


def pool_processes(pool) -> list:
    """The worker processes of a ``ProcessPoolExecutor`` (a private attribute before Python 3.14)."""
    procs = getattr(pool, "_processes", None) or {}
    return [p for p in list(procs.values()) if p is not None]


def kill_pool(pool) -> None:
    """SIGKILL every worker of ``pool`` now."""
    for p in pool_processes(pool):
        with contextlib.suppress(Exception):
            p.kill()


def stop_pool(pool) -> None:
    """Terminate ``pool``'s workers and shut it down, without waiting for the work in flight.

    Futures are not cancelled here: the executor marks what was pending as broken itself
    (cancelling them first races its manager thread, which then fails on a cancelled future).
    """
    procs = pool_processes(pool)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + STOP_TIMEOUT_S
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
    pool.shutdown(wait=True, cancel_futures=True)
