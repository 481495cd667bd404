"""The kernel engine on NVIDIA GPUs: numba-cuda, one thread per design.

The same scalar equations as the CPU kernel (:mod:`~strider_jax.engines.kernel.equations`,
compiled here as CUDA device code): thread ``i`` runs design ``i``'s whole step loop with
its state in registers (DiffEqGPU's ``EnsembleGPUKernel``, MPGOS). One kernel per
contact-mode family and precision; designs and states go to the device and the final states
come back as host arrays.

numpy shim: numba-cuda on the GPU image (numba 0.68.0 with numpy 2.5.2; also numba-cuda
0.30.4) fails on its first kernel compile with "module 'numpy' has no attribute
'row_stack'" (``numpy.row_stack``, deprecated in numpy 2.0, is gone from 2.5).
:func:`numpy_row_stack_shim` sets ``numpy.row_stack = numpy.vstack`` where it is missing,
before ``numba.cuda`` is imported (the two are the same function for the 2-D use numba
makes of it); remove it once numba-cuda stops using the name.
"""

from __future__ import annotations

import numpy as np

__all__ = ["THREADS_PER_BLOCK", "numpy_row_stack_shim", "run_cuda"]

THREADS_PER_BLOCK = 128


def numpy_row_stack_shim() -> bool:
    """Set ``numpy.row_stack = numpy.vstack`` if numpy lacks it; True where it was set."""
    if hasattr(np, "row_stack"):
        return False
    setattr(np, "row_stack", np.vstack)  # noqa: B010 (the name numba-cuda looks up)
    return True


numpy_row_stack_shim()

from numba import cuda  # noqa: E402 (after the shim)

from strider_jax.engines.kernel._cache import install  # noqa: E402
from strider_jax.engines.kernel.constants import MODE_LIFTOFF, N_PARAMS, N_STATE  # noqa: E402
from strider_jax.engines.kernel.equations import (  # noqa: E402
    read_design,
    run_free,
    run_liftoff,
)


def _cuda_cache() -> bool:
    """numba's disk cache for the CUDA kernels, keyed on the package's sources too
    (:mod:`~strider_jax.engines.kernel._cache`): numba-cuda keeps its own cache module
    (``numba.cuda.core.caching``), whose locators see only ``gpu.py``'s stamp; numba's
    built-in CUDA target uses numba's."""
    try:
        from numba.cuda.core import caching
    except ImportError:
        caching = None
    return install(caching)


CACHE = _cuda_cache()
"""Whether the CUDA kernels may use numba's disk cache."""


@cuda.jit(cache=CACHE)
def _free_f64(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
               settings[6], n_steps, mode, zoh)
        run_free(read_design(P, i), S, i, cfg, np.float64)


@cuda.jit(cache=CACHE)
def _free_f32(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
               settings[6], n_steps, mode, zoh)
        run_free(read_design(P, i), S, i, cfg, np.float32)


@cuda.jit(cache=CACHE)
def _liftoff_f64(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
               settings[6], n_steps, mode, zoh)
        run_liftoff(read_design(P, i), S, i, cfg, np.float64)


@cuda.jit(cache=CACHE)
def _liftoff_f32(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
               settings[6], n_steps, mode, zoh)
        run_liftoff(read_design(P, i), S, i, cfg, np.float32)


def run_cuda(P: np.ndarray, S: np.ndarray, settings: np.ndarray, n_steps: int, mode: int,
             zoh: int) -> np.ndarray:
    """Run every design of ``P`` (B, N_PARAMS) from ``S`` (B, N_STATE) on the GPU, one
    thread each; returns the final states (a host array). An empty batch compiles the
    kernel on one inert row.

    Raises:
        RuntimeError: no CUDA GPU is usable.
    """
    if not cuda.is_available():
        raise RuntimeError("numba.cuda finds no usable CUDA GPU")
    f32 = P.dtype == np.float32
    if mode == MODE_LIFTOFF:
        kernel = _liftoff_f32 if f32 else _liftoff_f64
    else:
        kernel = _free_f32 if f32 else _free_f64
    n = P.shape[0]
    if n == 0:  # compile: one row that has already ended (failure 0) runs no step
        P, S = np.zeros((1, N_PARAMS), P.dtype), np.zeros((1, N_STATE), S.dtype)
    d_states = cuda.to_device(S)
    blocks = -(-S.shape[0] // THREADS_PER_BLOCK)
    kernel[blocks, THREADS_PER_BLOCK](cuda.to_device(P), d_states,
                                      cuda.to_device(settings), np.int64(n_steps),
                                      np.int64(mode), np.int64(zoh))
    out = d_states.copy_to_host()
    return out[:n]
