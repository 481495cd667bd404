"""The kernel engine on NVIDIA GPUs: numba-cuda, each design's loop in one thread.

The same scalar equations as the CPU kernel (:mod:`~strider_jax.engines.kernel.equations`,
compiled here as CUDA device code): a thread runs a design's whole step loop with its state
in registers (DiffEqGPU's ``EnsembleGPUKernel``, MPGOS), and on :data:`SCHEDULE` ``"queue"``
takes the next design from an atomic counter when it has ended one (:func:`_queue_loop`).
One kernel per contact-mode family, precision and schedule; the fp32 kernels are capped at
:data:`MAX_REGISTERS_F32`. :func:`run_cuda_device` takes and returns device arrays (JAX's
through ``__cuda_array_interface__``, no copy through the host); :func:`run_cuda` takes and
returns host arrays. Measured choices: ``benchmarks/README.md`` (H100, 2026-12-25).

Out-of-line callees (:func:`out_of_line`, for experiments: ``benchmarks/kernel_gpu_variants.py``,
``benchmarks/cuda_ptx_report.py``): NVVM inlines every device function, so each of the
step's ``trig_near`` calls carries its own copy of libdevice's ``sinf``/``cosf`` range
reduction and the lift-off kernel's machine code is 218 KiB. Kept out of line
(``noinline`` on their definitions in the IR handed to NVVM) the code shrinks to 89-157
KiB, but the kernel runs no faster (0.82-1.04x): the instruction cache does not bound it.

numpy shim: numba-cuda on the GPU image (numba 0.68.0 with numpy 2.5.2; also numba-cuda
0.30.4) fails on its first kernel compile with "module 'numpy' has no attribute
'row_stack'" (``numpy.row_stack``, deprecated in numpy 2.0, is gone from 2.5).
:func:`numpy_row_stack_shim` sets ``numpy.row_stack = numpy.vstack`` where it is missing,
before ``numba.cuda`` is imported (the two are the same function for the 2-D use numba
makes of it); remove it once numba-cuda stops using the name.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Iterator
from typing import Any

import numpy as np

__all__ = ["MAX_REGISTERS_F32", "SCHEDULE", "THREADS_PER_BLOCK", "mark_noinline",
           "numpy_row_stack_shim", "out_of_line", "run_cuda", "run_cuda_device"]

THREADS_PER_BLOCK = 128

SCHEDULE = "queue"
"""How threads take designs: ``"grid"``, thread ``i`` runs design ``i``; ``"queue"``,
a thread that has ended its design takes the next from an atomic counter
(:func:`_queue_loop`): 1.20x the grid (H100, 2026-12-25)."""

MAX_REGISTERS_F32 = 168
"""The fp32 kernels' register cap a thread (``numba.cuda.jit(max_registers=...)``): NVVM
gives the lift-off kernel 183-190; at 168 (72 bytes of local memory against 32) a
multiprocessor holds 12 warps instead of 8, and the queue-scheduled kernel ran 1.32x and
1.37x faster in two runs (H100, 2026-12-25, ``benchmarks/kernel_gpu_variants.py``). The
fp64 kernels are not capped: at 255 registers, caps of 232 and 200 ran at the same rate and
168 at 0.83x (same card and day)."""


def numpy_row_stack_shim() -> bool:
    """Set ``numpy.row_stack = numpy.vstack`` if numpy lacks it; True where it was set."""
    if hasattr(np, "row_stack"):
        return False
    setattr(np, "row_stack", np.vstack)  # noqa: B010 (the name numba-cuda looks up)
    return True


numpy_row_stack_shim()

from numba import config as numba_config  # noqa: E402
from numba import cuda  # noqa: E402 (after the shim)
from numba.extending import register_jitable  # noqa: E402

from strider_jax.engines.kernel._cache import install, jitable_variant  # noqa: E402
from strider_jax.engines.kernel.constants import MODE_LIFTOFF, N_PARAMS, N_STATE  # noqa: E402
from strider_jax.engines.kernel.equations import (  # noqa: E402
    RUNNING,
    free_step,
    liftoff_step,
    read_design,
    read_state,
    run_free,
    run_liftoff,
    write_state,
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

_F32_OPTIONS = {} if numba_config.ENABLE_CUDASIM else {"max_registers": MAX_REGISTERS_F32}
"""The fp32 kernels' ``cuda.jit`` options (numba's CUDA simulator takes no register cap)."""


def mark_noinline(llvm_ir: str, names: tuple[str, ...]) -> tuple[str, int]:
    """``llvm_ir`` with the attribute ``noinline`` on the definitions of the numba
    functions ``names`` (matched by their mangled name, ``<len><name>B``), and how many
    definitions it marked."""
    keys = tuple(f"{len(name)}{name}B" for name in names)
    lines, marked = llvm_ir.split("\n"), 0
    for j, line in enumerate(lines):
        if not (line.startswith("define ") and any(key in line for key in keys)):
            continue
        head = line.rstrip()
        brace = head.endswith("{")  # llvmlite opens the body on the next line
        head = head[:-1].rstrip() if brace else head
        if " noinline" not in head[head.rindex(")"):]:
            lines[j] = f"{head} noinline" + (" {" if brace else "")
            marked += 1
    return "\n".join(lines), marked


@contextlib.contextmanager
def out_of_line(names: tuple[str, ...]) -> Iterator[list[int]]:
    """While active, kernels that compile keep ``names`` out of line
    (:func:`mark_noinline` on the IR numba-cuda hands to NVVM's ``compile_ir``); yields a
    list that gets the number of definitions marked in each IR module. Where numba-cuda
    has no ``compile_ir`` to wrap, nothing changes (the kernels inline as before)."""
    try:
        from numba.cuda.cudadrv import nvvm
    except ImportError:
        nvvm = None
    original = getattr(nvvm, "compile_ir", None)
    counts: list[int] = []
    if not names or original is None:
        yield counts
        return

    def compile_ir(llvmir: Any, **options: Any) -> Any:
        def mark(ir: Any) -> Any:
            text = ir.decode() if isinstance(ir, bytes) else ir
            if not isinstance(text, str):
                return ir
            text, marked = mark_noinline(text, names)
            counts.append(marked)
            return text
        if isinstance(llvmir, list | tuple):
            return original([mark(ir) for ir in llvmir], **options)
        return original(mark(llvmir), **options)

    nvvm.compile_ir = compile_ir
    try:
        yield counts
    finally:
        nvvm.compile_ir = original


@register_jitable
def _settings(settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    """The settings tuple ``cfg`` of :mod:`~strider_jax.engines.kernel.equations` from the
    float settings row and the integer settings."""
    return (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
            settings[6], n_steps, mode, zoh)


@cuda.jit(cache=CACHE)
def _free_f64(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = _settings(settings, n_steps, mode, zoh)
        run_free(read_design(P, i), S, i, cfg, np.float64)


@cuda.jit(cache=CACHE, **_F32_OPTIONS)
def _free_f32(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = _settings(settings, n_steps, mode, zoh)
        run_free(read_design(P, i), S, i, cfg, np.float32)


@cuda.jit(cache=CACHE)
def _liftoff_f64(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = _settings(settings, n_steps, mode, zoh)
        run_liftoff(read_design(P, i), S, i, cfg, np.float64)


@cuda.jit(cache=CACHE, **_F32_OPTIONS)
def _liftoff_f32(P, S, settings, n_steps, mode, zoh):  # noqa: ANN001, ANN202 (numba)
    i = cuda.grid(1)
    if i < S.shape[0]:
        cfg = _settings(settings, n_steps, mode, zoh)
        run_liftoff(read_design(P, i), S, i, cfg, np.float32)


def _queue_loop(step: Any, family: str) -> Any:
    """The loop over designs taken from ``queue`` for one mode family's ``step``
    (:func:`~strider_jax.engines.kernel.equations.free_step` or ``liftoff_step``): a thread
    that has ended its design writes it back and takes the next (``queue[0]``, an atomic
    counter), so a warp's lanes keep running steps until the batch is out of designs
    instead of waiting for the warp's longest design. Every iteration runs one step for
    each lane that has a design, so the lanes stay converged on the step. ``family``
    names the body (:func:`~strider_jax.engines.kernel._cache.jitable_variant`)."""

    def loop(P, S, cfg, queue, T):  # noqa: ANN001, ANN202 (numba)
        n = S.shape[0]
        i = cuda.atomic.add(queue, 0, 1)
        if i >= n:
            return
        p, state = read_design(P, i), read_state(S, i)
        while True:
            if state[6] != RUNNING or state[3] >= cfg[7]:
                write_state(S, i, state, T)
                i = cuda.atomic.add(queue, 0, 1)
                if i >= n:
                    return
                p, state = read_design(P, i), read_state(S, i)
            else:
                state = step(p, cfg, state, T)

    return jitable_variant(loop, family)


_queue_free = _queue_loop(free_step, "free")
_queue_liftoff = _queue_loop(liftoff_step, "liftoff")


@cuda.jit(cache=CACHE)
def _free_queue_f64(P, S, settings, n_steps, mode, zoh, queue):  # noqa: ANN001, ANN202
    cfg = _settings(settings, n_steps, mode, zoh)
    _queue_free(P, S, cfg, queue, np.float64)


@cuda.jit(cache=CACHE, **_F32_OPTIONS)
def _free_queue_f32(P, S, settings, n_steps, mode, zoh, queue):  # noqa: ANN001, ANN202
    cfg = _settings(settings, n_steps, mode, zoh)
    _queue_free(P, S, cfg, queue, np.float32)


@cuda.jit(cache=CACHE)
def _liftoff_queue_f64(P, S, settings, n_steps, mode, zoh, queue):  # noqa: ANN001, ANN202
    cfg = _settings(settings, n_steps, mode, zoh)
    _queue_liftoff(P, S, cfg, queue, np.float64)


@cuda.jit(cache=CACHE, **_F32_OPTIONS)
def _liftoff_queue_f32(P, S, settings, n_steps, mode, zoh, queue):  # noqa: ANN001, ANN202
    cfg = _settings(settings, n_steps, mode, zoh)
    _queue_liftoff(P, S, cfg, queue, np.float32)


def _on_device(x: Any) -> Any:
    """``x`` as a numba device array: a view of a device array (``__cuda_array_interface__``,
    a JAX array on the GPU among them), else a copy of a host array."""
    if hasattr(x, "__cuda_array_interface__"):
        if hasattr(x, "block_until_ready"):  # JAX computes asynchronously
            x.block_until_ready()
        return cuda.as_cuda_array(x)
    return cuda.to_device(np.ascontiguousarray(x))


def run_cuda_device(P: Any, S: Any, settings: np.ndarray, n_steps: int, mode: int,
                    zoh: int, rows: int | None = None) -> Any:
    """Run the first ``rows`` designs (default all) of ``P`` (B, N_PARAMS) from ``S``
    (B, N_STATE) on the GPU, a design's loop in one thread; ``P`` and ``S`` host or device
    arrays (JAX's too, read in place and left unchanged). Returns the states, a numba
    device array (B, N_STATE), synchronised: the first ``rows`` final, the rest ``S``'s.
    An empty batch compiles the kernel on one inert row.

    Raises:
        RuntimeError: no CUDA GPU is usable.
    """
    if not cuda.is_available():
        raise RuntimeError("numba.cuda finds no usable CUDA GPU")
    compile_only = P.shape[0] == 0
    if compile_only:  # one row that has already ended (failure 0) runs no step
        P, S = np.zeros((1, N_PARAMS), P.dtype), np.zeros((1, N_STATE), S.dtype)
    if hasattr(S, "__cuda_array_interface__"):
        d_states = cuda.device_array(S.shape, S.dtype)
        d_states.copy_to_device(_on_device(S))
    else:
        d_states = cuda.to_device(np.array(S, order="C"))
    run = d_states[: d_states.shape[0] if rows is None else rows]
    if run.shape[0] == 0:  # nothing to run (no grid of zero blocks)
        return d_states
    kernel, blocks, extra = _launch(np.dtype(P.dtype), mode, run.shape[0], SCHEDULE)
    with warnings.catch_warnings():
        if compile_only:  # numba-cuda warns of the one-row grid's occupancy
            warnings.filterwarnings("ignore", message=".*Grid size .* under-utilization")
        kernel[blocks, THREADS_PER_BLOCK](_on_device(P), run, cuda.to_device(settings),
                                          np.int64(n_steps), np.int64(mode), np.int64(zoh),
                                          *extra)
    cuda.synchronize()
    return d_states[:0] if compile_only else d_states


def run_cuda(P: np.ndarray, S: np.ndarray, settings: np.ndarray, n_steps: int, mode: int,
             zoh: int) -> np.ndarray:
    """:func:`run_cuda_device` from and to host arrays: the final states (B, N_STATE)."""
    return run_cuda_device(P, S, settings, n_steps, mode, zoh).copy_to_host()


def _launch(dtype: np.dtype, mode: int, rows: int, schedule: str) -> tuple[Any, int, tuple]:
    """The kernel for ``dtype``, ``mode`` and ``schedule``, its number of blocks for
    ``rows`` designs and its extra arguments (the queue's counter). ``"grid"``: a thread a
    design; ``"queue"``: threads taking designs from an atomic counter (:func:`_queue_loop`)
    in at most 16 blocks a multiprocessor (more than fit: 2-3 are resident at these
    kernels' registers; the rest start as those end and find the queue drained)."""
    f32, liftoff = dtype == np.float32, mode == MODE_LIFTOFF
    blocks = -(-rows // THREADS_PER_BLOCK)
    if schedule == "grid":
        kernel = (_liftoff_f32 if f32 else _liftoff_f64) if liftoff else \
            (_free_f32 if f32 else _free_f64)
        return kernel, blocks, ()
    if schedule != "queue":
        raise ValueError(f"schedule = {schedule!r} is invalid; allowed: grid|queue")
    kernel = (_liftoff_queue_f32 if f32 else _liftoff_queue_f64) if liftoff else \
        (_free_queue_f32 if f32 else _free_queue_f64)
    device = getattr(cuda, "get_current_device", None)  # numba's simulator has none
    resident = 16 * device().MULTIPROCESSOR_COUNT if device else blocks
    return kernel, min(blocks, resident), (cuda.to_device(np.zeros(1, np.int64)),)
