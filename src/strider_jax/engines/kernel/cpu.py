"""The kernel engine on the CPU: serial ``numba.njit(nogil=True)`` loops, one thread per core.

One native function per contact-mode family (free, lift-off) and precision runs the whole
step loop of designs ``lo..hi-1``, 16 designs at a time in SIMD lanes
(:mod:`~strider_jax.engines.kernel.lanes`), whose hand-offs finish in the scalar loops
(:func:`~strider_jax.engines.kernel.equations.run_free`,
:func:`~strider_jax.engines.kernel.equations.run_liftoff`).
:func:`run_cpu` hands slices of designs to a pool of :func:`worker_count` threads; the
functions release the GIL, so the slices run on all cores at once (numba's ``nogil``
threading pattern). This replaces numba's ``parallel=True``/``prange``, whose parfor passes
tripled the cold compile (33 s against 11 s, measured on the 2-core CI machine) at the same
run time.

``error_model="numpy"``: a division by zero gives ``inf``/``nan`` as in XLA (numba's default
raises ``ZeroDivisionError`` and checks every division). ``fastmath`` stays off, so fp64
agrees with the XLA engine to rounding. Compiled programs are cached on disk (``cache=True``:
in ``__pycache__`` beside this file, or under ``$NUMBA_CACHE_DIR`` where that is set), keyed
also on the equations' source (:mod:`~strider_jax.engines.kernel._cache`).
"""

from __future__ import annotations

import functools
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from numba import njit

from strider_jax.engines.kernel._cache import CACHE
from strider_jax.engines.kernel.constants import MODE_LIFTOFF
from strider_jax.engines.kernel.equations import read_design, run_free, run_liftoff
from strider_jax.engines.kernel.lanes import LANES, run_free_lanes_rows, run_liftoff_lanes_rows

__all__ = ["SLICE", "run_cpu", "worker_count"]

SLICE = 16
"""Designs per task handed to a thread (small, so that slow designs spread evenly)."""

LANES_SLICE = 4 * LANES
"""Fewest designs per task of the lanes (:mod:`~strider_jax.engines.kernel.lanes`):
a lane whose design ends takes the task's next, so a task holds several lanes' worth;
tasks are half a thread's share of the batch, at least this."""

_OPTIONS = {"nogil": True, "cache": CACHE, "error_model": "numpy"}


@njit(**_OPTIONS)
def _free_f64(P, S, settings, n_steps, mode, zoh, lo, hi):  # noqa: ANN001, ANN202 (numba)
    cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
           settings[6], n_steps, mode, zoh)
    for i in range(lo, hi):
        run_free(read_design(P, i), S, i, cfg, np.float64)


@njit(**_OPTIONS)
def _free_f32(P, S, settings, n_steps, mode, zoh, lo, hi):  # noqa: ANN001, ANN202 (numba)
    cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
           settings[6], n_steps, mode, zoh)
    for i in range(lo, hi):
        run_free(read_design(P, i), S, i, cfg, np.float32)


@njit(**_OPTIONS)
def _liftoff_f64(P, S, settings, n_steps, mode, zoh, lo, hi):  # noqa: ANN001, ANN202 (numba)
    cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
           settings[6], n_steps, mode, zoh)
    for i in range(lo, hi):
        run_liftoff(read_design(P, i), S, i, cfg, np.float64)


@njit(**_OPTIONS)
def _liftoff_f32(P, S, settings, n_steps, mode, zoh, lo, hi):  # noqa: ANN001, ANN202 (numba)
    cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
           settings[6], n_steps, mode, zoh)
    for i in range(lo, hi):
        run_liftoff(read_design(P, i), S, i, cfg, np.float32)


def worker_count() -> int:
    """Threads for :func:`run_cpu`: ``$STRIDER_KERNEL_THREADS`` where set, else the cores
    this process may run on."""
    value = os.environ.get("STRIDER_KERNEL_THREADS", "").strip()
    if value:
        if not value.isdigit() or int(value) < 1:
            raise ValueError(f"STRIDER_KERNEL_THREADS = {value!r} is invalid; allowed: an "
                             "integer >= 1 (unset: the cores this process may run on)")
        return int(value)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


@functools.cache
def _pool(workers: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(workers, thread_name_prefix="strider-kernel")


def _run_parallel(run, args: tuple, n: int, size: int) -> None:  # noqa: ANN001
    """``run(*args, lo, hi)`` over ``0..n-1`` in tasks of ``size`` designs on the pool."""
    workers = worker_count()
    if workers == 1 or n <= size:
        run(*args, np.int64(0), np.int64(n))
        return
    tasks = [_pool(workers).submit(run, *args, np.int64(lo), np.int64(min(lo + size, n)))
             for lo in range(0, n, size)]
    for task in tasks:
        task.result()


def run_cpu(P: np.ndarray, S: np.ndarray, settings: np.ndarray, n_steps: int, mode: int,
            zoh: int) -> np.ndarray:
    """Run every design of ``P`` (B, N_PARAMS) from ``S`` (B, N_STATE), in place; returns
    ``S``. ``settings`` (7,) in the same dtype (float32 or float64).

    Every mode runs in SIMD lanes (:mod:`~strider_jax.engines.kernel.lanes`); the designs
    they hand off (a step that moves an angle beyond ``NEAR_ANGLE``) go on in the scalar
    kernel from where they stopped, which gives what the scalar kernel gives alone."""
    f32 = P.dtype == np.float32
    n = P.shape[0]
    tail = (settings, np.int64(n_steps), np.int64(mode), np.int64(zoh))
    if mode == MODE_LIFTOFF:
        lanes = run_liftoff_lanes_rows
        scalar = _liftoff_f32 if f32 else _liftoff_f64
    else:
        lanes = run_free_lanes_rows
        scalar = _free_f32 if f32 else _free_f64
    handoff = np.zeros(n, np.int8)
    share = -(-n // (2 * worker_count()))
    precision = np.float32 if f32 else np.float64
    _run_parallel(lambda *a: lanes(*a, precision), (P, S, handoff, *tail), n,
                  max(LANES_SLICE, share))
    rest = np.flatnonzero(handoff)
    if rest.size:
        P_rest, S_rest = P[rest], S[rest]
        _run_parallel(scalar, (P_rest, S_rest, *tail), rest.size, SLICE)
        S[rest] = S_rest
    return S
