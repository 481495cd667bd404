"""The kernel engine's host side: release state and metrics from JAX, the loop in numba.

:func:`simulate_kernel` runs, for a batch of designs,

1. one jitted, vmapped call of the contact mode's ``initial_state`` (the release state, as
   every engine) that also packs the designs and states into flat rows
   (:mod:`~strider_jax.engines.kernel.layout`);
2. the kernel: every design's step loop from its release state to its end, on the CPU
   (:mod:`~strider_jax.engines.kernel.cpu`) or an NVIDIA GPU
   (:mod:`~strider_jax.engines.kernel.gpu`), from the scalar equations of
   :mod:`~strider_jax.engines.kernel.equations`;
3. one jitted, vmapped call of :func:`~strider_jax.physics.metrics.step_result` on the release
   and final states, so every column the XLA engine writes, this engine writes.

The two JAX programs run in blocks of :data:`ROW_BLOCK` rows (:func:`_rowwise`), one
compiled block program whatever the batch, so a design's result does not depend on the
batch it is simulated in (the loop's does not: one design per lane or thread).

The constants of a run (``dt``, ``t_max``, ``penetration_tol``, ``baumgarte``,
``max_speed``, ``n_steps``, the contact mode and the control hold) are kernel arguments:
one compiled program per precision and target serves every :class:`Config`.

A target that cannot import or compile raises :class:`KernelUnavailable` (the reason in its
message); :func:`~strider_jax.physics.simulate.simulate` then falls back to the XLA engine
with one warning.
"""

from __future__ import annotations

import functools
import math
import traceback
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.batching import pad_rows, padded_size, take_rows
from strider_jax.core.config import Config, Contact, ControlHold
from strider_jax.core.design import Design
from strider_jax.core.types import State, StepResult
from strider_jax.engines.kernel.constants import (
    MODE_LENIENT,
    MODE_LIFTOFF,
    MODE_STRICT,
    N_PARAMS,
    N_STATE,
)
from strider_jax.engines.kernel.layout import pack_designs, pack_states, unpack_states
from strider_jax.physics import modes
from strider_jax.physics.metrics import step_result
from strider_jax.physics.model import chain_constants

__all__ = ["KernelUnavailable", "kernel_available", "kernel_target", "settings_row",
           "simulate_kernel"]

_MODES = {Contact.LENIENT: MODE_LENIENT, Contact.STRICT: MODE_STRICT,
          Contact.LIFTOFF: MODE_LIFTOFF}

Runner = Callable[[Any, Any, np.ndarray, int, int, int], Any]
"""A target's loop: designs, release states (host arrays, or device arrays for CUDA), settings,
``n_steps``, ``mode``, ``zoh`` -> the final states (host, or device for CUDA)."""


ROW_BLOCK: dict[str, int | None] = {"cpu": 16, "cuda": 1 << 14}
"""Rows of each block of the release-state and metrics programs per target
(:func:`_rowwise`; a batch is padded to :func:`~strider_jax.core.batching.padded_size`,
at least one block). XLA's CPU code for a longer array rounds some rows differently
(vector loops and their remainders): 50 of 143 designs' packed release states differed
in their last bits alone and in a batch of 1000 (2026-12-25), which an ill-conditioned
step grows to a different outcome; in blocks, every row runs the same program. A GPU
block fills the card (smaller blocks would run one after another); a batch of fewer
rows is padded to it (the loop runs only the batch's rows)."""


def _rowwise(fn: Callable[..., Any], *trees: Any, block: int | None) -> Any:
    """``fn(*trees)`` (every leaf with the same leading axis ``m``) in ``lax.map`` blocks of
    ``block`` rows where ``block`` is given (``m`` a multiple of it), else in one call."""
    if block is None:
        return fn(*trees)
    m = jax.tree.leaves(trees)[0].shape[0]
    blocks = jax.tree.map(lambda x: x.reshape(m // block, block, *x.shape[1:]), trees)
    out = jax.lax.map(lambda t: fn(*t), blocks)
    return jax.tree.map(lambda x: x.reshape(m, *x.shape[2:]), out)


class KernelUnavailable(RuntimeError):
    """The kernel engine cannot run here (numba missing, or its compile failed)."""


def kernel_target(platform: str | None = None) -> str:
    """``"cuda"`` on a JAX GPU backend, else ``"cpu"``."""
    platform = platform or jax.default_backend()
    return "cuda" if platform in ("gpu", "cuda") else "cpu"


def _load(target: str) -> Runner:
    if target == "cuda":
        from strider_jax.engines.kernel.gpu import run_cuda_device
        return run_cuda_device
    from strider_jax.engines.kernel.cpu import run_cpu
    return run_cpu


@functools.cache
def _compiled(target: str, dtype_name: str, mode: int) -> Runner | str:
    """The target's runner, compiled for ``dtype_name`` and the contact ``mode`` (on an
    empty batch), or the reason it cannot be (a string). Cached per process: a failure is
    reported once."""
    try:
        run = _load(target)
        dtype = np.dtype(dtype_name)
        run(np.zeros((0, N_PARAMS), dtype), np.zeros((0, N_STATE), dtype),
            np.zeros(7, dtype), 1, mode, 0)
    except Exception as error:  # noqa: BLE001 (any import or compile failure: fall back)
        if _users_error(error, target):  # not cached: the user's to fix
            raise
        where = traceback.extract_tb(error.__traceback__)[-1]
        message = str(error).splitlines()[0] if str(error) else ""
        return (f"{type(error).__name__}: {message} (raised at "
                f"{Path(where.filename).name}:{where.lineno})")
    return run


def _users_error(error: Exception, target: str) -> bool:
    """Whether a kernel's ``error`` is bad input for the user to fix, raised, not a fallback:
    the CPU kernel's ``ValueError`` (``STRIDER_KERNEL_THREADS``)."""
    return isinstance(error, ValueError) and target == "cpu"


def kernel_available(config: Config, target: str | None = None) -> bool:
    """Whether the kernel engine imports and compiles for ``target`` (default
    :func:`kernel_target`), ``config``'s precision and contact mode; compiles it on first
    use (cached on disk)."""
    run = _compiled(target or kernel_target(), np.dtype(config.dtype).name,
                    _MODES[config.contact])
    return not isinstance(run, str)


def settings_row(config: Config) -> np.ndarray:
    """The kernel's float settings ``(dt, t_max, t_max - 1e-3 dt, penetration_tol,
    -2 omega, omega^2, max_speed)`` (7,), each rounded once to ``config.dtype`` as the
    JAX modes round these Python floats."""
    omega = config.baumgarte
    values = [config.dt, config.t_max, config.t_max - 1e-3 * config.dt,
              config.resolved_penetration_tol, -2.0 * omega, omega**2, config.max_speed]
    return np.array(values, dtype=np.dtype(config.dtype))


@partial(jax.jit, static_argnames=("config", "block"))
def _prepare(designs: Design, config: Config,
             block: int | None = None) -> tuple[State, jax.Array, jax.Array]:
    def prepare(designs: Design) -> tuple[State, jax.Array, jax.Array]:
        consts = jax.vmap(chain_constants)(designs)
        init = modes.contact_mode(config).initial_state
        start = jax.vmap(partial(init, config=config))(designs, consts)
        return start, pack_designs(designs, consts), pack_states(start, config.dtype)

    return _rowwise(prepare, designs, block=block)


@partial(jax.jit, static_argnames=("config", "block"))
def _finish(designs: Design, start: State, rows: jax.Array, config: Config,
            block: int | None = None) -> tuple[StepResult, jax.Array]:
    def finish(designs: Design, start: State, rows: jax.Array) -> tuple[StepResult, jax.Array]:
        final = unpack_states(rows, start)
        return (jax.vmap(partial(step_result, config=config))(designs, start, final),
                final.step)

    return _rowwise(finish, designs, start, rows, block=block)


def simulate_kernel(designs: Design, config: Config, target: str | None = None,
                    with_steps: bool = False) -> StepResult | tuple[StepResult, jax.Array]:
    """Simulate a batch of designs with the kernel engine.

    Args:
        designs: a :class:`Design` with any leading batch shape, in ``config.dtype``
            (not validated here: :func:`strider_jax.physics.simulate` validates).
        config: static settings; ``save_trajectory`` and ``early_exit=False`` are refused.
        target: ``"cpu"`` or ``"cuda"`` (default :func:`kernel_target`).
        with_steps: also return each design's RK4 step count (``State.step``).

    Returns:
        The :class:`StepResult` with the designs' batch shape (and the step counts).

    Raises:
        ValueError: a trajectory or reverse-mode config, an unknown target, or a bad
            ``STRIDER_KERNEL_THREADS``.
        KernelUnavailable: the target cannot import or compile the kernel.
    """
    if config.save_trajectory or not config.early_exit:
        raise ValueError("engine = 'kernel' is forward only: save_trajectory and "
                         "early_exit = False need engine = 'xla'")
    target = target or kernel_target()
    if target not in ("cpu", "cuda"):
        raise ValueError(f"target = {target!r} is invalid; allowed: cpu|cuda")
    dtype = np.dtype(config.dtype)
    run = _compiled(target, dtype.name, _MODES[config.contact])
    if isinstance(run, str):
        raise KernelUnavailable(f"the {target} kernel does not compile here ({run})")
    shape = designs.batch_shape
    n = math.prod(shape)
    block = ROW_BLOCK[target]  # None: the whole batch in one call
    m = padded_size(n) if block is None else max(padded_size(n), block)  # the loop: n rows
    flat = jax.device_put(pad_rows(jax.tree.map(  # on the device once, for both programs
        lambda x: np.reshape(np.asarray(x), (n, *x.shape[len(shape):])), designs), m))
    start, params, states = _prepare(flat, config, block)
    hold = int(config.control_hold is ControlHold.ZOH)
    tail = (settings_row(config), modes.n_steps(config), _MODES[config.contact], hold)
    try:  # the first hand-off compiles the scalar loop (a compile that may fail here)
        if target == "cuda":  # JAX's device arrays, read in place; the first n rows run
            rows = _as_jax(run(params, states, *tail, rows=n))
        else:  # writable host copies (no JAX operation: nothing compiles for a new n)
            rows = np.array(states, dtype=dtype, order="C")
            rows[:n] = run(np.array(np.asarray(params)[:n], dtype=dtype, order="C"),
                           rows[:n], *tail)
    except Exception as error:  # noqa: BLE001 (a numba failure: fall back, never crash)
        if _users_error(error, target):
            raise
        message = str(error).splitlines()[0] if str(error) else ""
        raise KernelUnavailable(f"the {target} kernel failed ({type(error).__name__}: "
                                f"{message})") from error
    result, steps = _finish(flat, start, jnp.asarray(rows), config, block)
    result, steps = jax.tree.map(lambda x: jax.device_put(np.reshape(x, shape)),
                                 take_rows((result, steps), n))
    return (result, steps) if with_steps else result


def _as_jax(rows: Any) -> jax.Array:
    """The kernel's final states (a numba device array) as a JAX array: copied on the
    device where JAX runs on the GPU (and waited for: JAX's buffer does not keep numba's
    alive), else through the host."""
    if kernel_target() != "cuda":
        return jnp.asarray(rows.copy_to_host())
    copy = jnp.array(rows)  # __cuda_array_interface__: a device-to-device copy
    copy.block_until_ready()
    return copy
