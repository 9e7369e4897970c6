"""Per-shape work on both cores: `parallel_map(fn, n)` runs fn(0) ... fn(n - 1) in forked worker
processes, which inherit fn and its data (nothing is pickled on the way in; results come back
pickled). Not threads: the per-shape steps hold the GIL in many small numpy calls, and their large
temporaries are fresh memory maps whose page faults serialize threads on the address space lock."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor

WORKERS = None  # worker processes; None: one per core
_JOB = None  # the function the forked workers call


def _worker_init():
    """Keep freed memory in the worker's heap (glibc): a fresh memory map for every large temporary
    costs page faults, which made two workers barely faster than one. Only the short-lived
    worker processes are changed."""
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD
        libc.mallopt(-1, 1 << 30)  # M_TRIM_THRESHOLD
    except (OSError, AttributeError):
        pass


def _run(i):
    return _JOB(i)


def parallel_map(fn, n: int, parallel: bool = True, done=None, workers: int | None = None, sizes=None) -> list:
    """[fn(0), ..., fn(n - 1)], in forked worker processes when parallel, n > 1, more than one core
    and fork exist (else in this process). done: called as done(count) after each result;
    workers: at most this many processes (default WORKERS, else one per core); sizes: (n,) how
    much work each job is, roughly: the largest are handed out first, so that a long job does not
    start last while the other workers wait (the results stay in index order)."""
    global _JOB
    workers = min(n, workers or WORKERS or os.cpu_count() or 1)
    if not parallel or workers <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        out = []
        for i in range(n):
            out.append(fn(i))
            if done:
                done(len(out))
        return out
    from concurrent.futures import as_completed

    _JOB = fn
    try:
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                                 initializer=_worker_init) as pool:
            order = range(n) if sizes is None else sorted(range(n), key=lambda i: -sizes[i])
            futures = {i: pool.submit(_run, i) for i in order}
            for count, _ in enumerate(as_completed(futures.values())):
                if done:
                    done(count + 1)
            return [futures[i].result() for i in range(n)]
    finally:
        _JOB = None
