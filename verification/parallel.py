"""A local process pool started once, reused across calls, that works from a plain script (no main guard).

:func:`local_pool` returns a :class:`concurrent.futures.ProcessPoolExecutor` on multiprocessing's
``forkserver``: one clean server process imports numpy, scipy and the simulators once, and every worker
is forked from it in milliseconds, so a sweep or a Monte-Carlo batch pays no interpreter start-up per
call. The pool lives until the interpreter exits (or :func:`shutdown`); a call with another worker
count, or after a worker died, starts a new one.

Why not ``spawn`` (or a plain ``forkserver``): both re-run the caller's main module in every worker, so
a script without ``if __name__ == "__main__":`` that calls a pool starts the pool again from inside
each worker and dies with ``BrokenProcessPool``. Here the server records where the caller's main module
lives without running it, which is what multiprocessing checks before re-running it; workers
therefore never execute the caller's script. The price: a function defined in that script cannot be
sent to the pool (it does not exist in the workers); ship library functions.

Workers run one BLAS thread each (``OMP_NUM_THREADS=1`` and friends, as a ``dask.distributed`` nanny
sets them), so local results are the bits a Dask worker computes, and two busy workers on two cores do
not fight over BLAS threads. ``fork`` is not used: forking a process that already runs threads (a
progress bar, a Dask client, BLAS) can deadlock, and its workers would inherit the parent's caches.
"""

from __future__ import annotations

import atexit
import importlib.machinery
import multiprocessing
import multiprocessing.forkserver
import multiprocessing.spawn
import os
import sys
import threading
from concurrent.futures import ProcessPoolExecutor

__all__ = ["local_pool", "shutdown"]

# modules the server imports once, so that forked workers start with them loaded
PRELOAD = (
    "servosynth.verification.parallel",
    "numpy",
    "scipy.linalg",
    "scipy.integrate",
    "servosynth.verification.sampled",
    "servosynth.verification.robot",
)
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
_MAIN_PATH = "SERVOSYNTH_POOL_MAIN_PATH"
_MAIN_NAME = "SERVOSYNTH_POOL_MAIN_NAME"

_lock = threading.Lock()
_pool: ProcessPoolExecutor | None = None
_pool_workers = 0


def _mark_main_as_loaded() -> None:
    """In the forkserver: make its ``__main__`` look like the caller's main module (path or name), so
    that multiprocessing's preparation of each forked worker finds it loaded and does not run it."""
    main = sys.modules.get("__main__")
    if main is None:
        return
    path, name = os.environ.get(_MAIN_PATH), os.environ.get(_MAIN_NAME)
    if path:
        main.__file__ = path
    if name:
        main.__spec__ = importlib.machinery.ModuleSpec(name, None)


if os.environ.get(_MAIN_PATH) or os.environ.get(_MAIN_NAME):
    _mark_main_as_loaded()


def _start_server() -> None:
    """Start multiprocessing's forkserver with our preload, thread limits and main-module marker."""
    prep = multiprocessing.spawn.get_preparation_data("servosynth-pool")
    extra = {v: "1" for v in _THREAD_VARS if v not in os.environ}
    extra[_MAIN_PATH] = prep.get("init_main_from_path", "")
    extra[_MAIN_NAME] = prep.get("init_main_from_name", "")
    saved = {k: os.environ.get(k) for k in extra}
    multiprocessing.get_context("forkserver").set_forkserver_preload(list(PRELOAD))
    os.environ.update(extra)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def local_pool(workers: int | None = None) -> ProcessPoolExecutor:
    """The shared process pool with ``workers`` processes (default: the CPUs this process may use).

    Started on first use and reused by later calls with the same count; do not shut it down with
    ``with``: call :func:`shutdown` (or let the interpreter exit).
    """
    global _pool, _pool_workers
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    n = max(1, int(workers or 1))
    with _lock:
        broken = _pool is not None and getattr(_pool, "_broken", False)
        if _pool is not None and (_pool_workers != n or broken):
            _pool.shutdown(wait=not broken, cancel_futures=True)
            _pool = None
        if _pool is None:
            _start_server()
            _pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("forkserver"))
            _pool_workers = n
        return _pool


def shutdown() -> None:
    """Stop the shared pool's workers (a later :func:`local_pool` starts new ones)."""
    global _pool
    with _lock:
        if _pool is not None:
            _pool.shutdown(wait=True, cancel_futures=True)
            _pool = None


atexit.register(shutdown)
