"""The fused forward engine: a fixed set of lanes, each design stopping on its own.

The XLA engine (:func:`strider_jax.physics.integrate.integrate` under ``vmap``) runs every design
of a batch until the slowest has ended: a batch of ``B`` designs costs ``B * max_i n_i``
design-steps. Here ``L`` lanes run blocks of ``k`` RK4 steps of the contact mode's own
step function (one ``lax.while_loop`` over blocks, a ``lax.scan`` of ``k`` steps inside,
``vmap`` over the lanes). After each block, every lane whose design has ended writes that
design's final :class:`~strider_jax.core.types.State` to an output buffer at the design's
index and takes the next design of the queue (lane refill), so the batch costs about

$$\\sum_i \\lceil n_i / k \\rceil k + \\text{tail} \\quad\\text{design-steps, not}\\quad
B \\max_i n_i ,$$

the tail being the last designs' steps while the queue is empty. Designs that end at
release (``infeasible_start``) never take a lane. The metrics come from the same
:func:`~strider_jax.physics.metrics.step_result` on the same release and final states as the XLA
engine, so both engines give the same results (to rounding: XLA may fuse the same
arithmetic differently in the two programs).

Forward only: no trajectory and no reverse mode (``while_loop``, scatter); gradients and
``save_trajectory`` stay on the XLA engine.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config, is_integer
from strider_jax.core.design import Design
from strider_jax.core.types import ChainConstants, State, StepResult
from strider_jax.physics import modes
from strider_jax.physics.metrics import step_result
from strider_jax.physics.model import chain_constants

__all__ = ["simulate_fused", "fused_results", "fused_states", "default_lanes", "DEFAULT_BLOCK"]

DEFAULT_BLOCK = 20
"""RK4 steps per block between lane refills (a lane that ends mid-block idles for the rest
of it: ``k / 2`` steps a design on average)."""

_CPU_LANES = 64
_GPU_LANES = 2**17

InitialState = Callable[[Design, ChainConstants, Config], State]
Step = Callable[[Design, ChainConstants, State, Config], State]


def contact_mode(config: Config) -> tuple[InitialState, Step]:
    """The contact mode's ``(initial_state, step)`` pair, chosen from the static config
    (:func:`strider_jax.physics.modes.contact_mode`).

    ``initial_state(design, consts, config) -> State`` and ``step(design, consts, state,
    config) -> State`` of one design (no batch axis); ``step`` freezes a state that is
    ``done``. The engine uses nothing else of a mode, so it runs every contact mode.
    """
    mode = modes.contact_mode(config)
    return mode.initial_state, mode.step


def default_lanes(platform: str | None = None) -> int:
    """Lanes of the fused engine on ``platform``: 64 on the CPU (measured, README), 2^17
    on accelerators (the XLA engine's GPU chunk)."""
    platform = platform or jax.default_backend()
    return _CPU_LANES if platform == "cpu" else _GPU_LANES


def _take(tree: Any, index: jax.Array) -> Any:
    return jax.tree.map(lambda x: x[index], tree)


def _where(mask: jax.Array, a: Any, b: Any) -> Any:
    """``a`` where ``mask`` (L,) else ``b``, leaf by leaf (mask broadcast over trailing axes)."""
    def pick(x: jax.Array, y: jax.Array) -> jax.Array:
        m = mask.reshape(mask.shape + (1,) * (x.ndim - 1))
        return jnp.where(m, x, y)

    return jax.tree.map(pick, a, b)


def fused_states(designs: Design, config: Config, lanes: int, block: int = DEFAULT_BLOCK,
                 unroll: int = 1) -> tuple[State, State, jax.Array]:
    """Release and final states of a batch of designs by lane refill (traceable).

    Args:
        designs: a batch, every field with one leading axis ``(B,)``, in ``config.dtype``.
        config: static settings (contact mode, ``dt``, ``t_max``, ...).
        lanes: number of lanes ``L`` (static; at most ``B`` are used).
        block: RK4 steps per block ``k`` between refills (static).
        unroll: ``lax.scan`` unroll of the block (static).

    Returns:
        ``(start, final, blocks)``: the :class:`~strider_jax.core.types.State` at release and
        at the end of every design, leaves (B, ...); and the number of blocks run, ().
    """
    init_fn, step_fn = contact_mode(config)
    (n,) = designs.batch_shape
    n_lanes = max(1, min(lanes, n))
    consts = jax.vmap(chain_constants)(designs)
    start = jax.vmap(partial(init_fn, config=config))(designs, consts)
    # the queue: designs still running at release first, in index order
    order = jnp.argsort(start.done, stable=True).astype(jnp.int32)
    n_run = jnp.sum(~start.done).astype(jnp.int32)
    slot = jnp.arange(n_lanes, dtype=jnp.int32)
    active = slot < n_run
    index = jnp.where(active, order[jnp.minimum(slot, n - 1)], n)
    safe = jnp.minimum(index, n - 1)
    lane = (_take(designs, safe), _take(consts, safe), _take(start, safe))
    # every design finishes within ceil(n_steps / k) blocks of taking a lane, so each such
    # window retires at least min(L, left) designs: a bound that never binds
    per_design = -(-modes.n_steps(config) // block) + 1
    max_blocks = per_design * (n // n_lanes + 2)

    step = jax.vmap(partial(step_fn, config=config))

    def run_block(design: Design, const: ChainConstants,
                  state: State) -> State:
        def body(s: State, _: Any) -> tuple[State, None]:
            return step(design, const, s), None

        return jax.lax.scan(body, state, None, length=block, unroll=unroll)[0]

    def cond(carry: tuple[Any, ...]) -> jax.Array:
        _, _, active, _, _, b = carry
        return jnp.any(active) & (b < max_blocks)

    def body(carry: tuple[Any, ...]) -> tuple[Any, ...]:
        (design, const, state), index, active, queued, final, b = carry
        state = run_block(design, const, state)
        ended = active & state.done
        # write finished designs at their index (index n: dropped)
        target = jnp.where(ended, index, n)
        final = jax.tree.map(lambda buf, x: buf.at[target].set(x, mode="drop"), final, state)
        # refill: the j-th finished lane takes queue entry queued + j
        rank = jnp.cumsum(ended.astype(jnp.int32)) - 1
        position = queued + rank
        take = ended & (position < n_run)
        new = order[jnp.clip(position, 0, n - 1)]
        loaded = (_take(designs, new), _take(consts, new), _take(start, new))
        lane = _where(take, loaded, (design, const, state))
        index = jnp.where(take, new, jnp.where(ended, n, index))
        active = jnp.where(ended, take, active)
        queued = queued + jnp.sum(take).astype(jnp.int32)
        return lane, index, active, queued, final, b + 1

    carry = (lane, index, active, jnp.minimum(n_run, n_lanes), start, jnp.zeros((), jnp.int32))
    *_, final, blocks = jax.lax.while_loop(cond, body, carry)
    return start, final, blocks


def fused_results(designs: Design, config: Config, lanes: int, block: int = DEFAULT_BLOCK,
                  unroll: int = 1) -> tuple[StepResult, jax.Array, jax.Array]:
    """:func:`fused_states` and the metrics (traceable): ``(result, steps, blocks)`` with
    the :class:`StepResult` and RK4 step counts (B,) and the number of blocks run ()."""
    start, final, blocks = fused_states(designs, config, lanes, block, unroll)
    result = jax.vmap(partial(step_result, config=config))(designs, start, final)
    return result, final.step, blocks


_fused_jit = jax.jit(fused_results, static_argnames=("config", "lanes", "block", "unroll"))


def simulate_fused(designs: Design, config: Config, lanes: int | None = None,
                   block: int = DEFAULT_BLOCK, unroll: int = 1,
                   with_steps: bool = False) -> StepResult | tuple[StepResult, jax.Array]:
    """Simulate a batch of designs with the fused engine.

    Args:
        designs: a :class:`Design` with any leading batch shape, in ``config.dtype``
            (not validated here: :func:`strider_jax.simulate` validates).
        config: static settings; ``save_trajectory`` and ``early_exit=False`` are refused.
        lanes: lanes ``L`` (default :func:`default_lanes`); results do not depend on it.
        block: RK4 steps per block between refills.
        unroll: ``lax.scan`` unroll inside a block.
        with_steps: also return each design's RK4 step count (``State.step``).

    Returns:
        The :class:`StepResult` with the designs' batch shape (and the step counts).

    Raises:
        ValueError: a trajectory or reverse-mode config, or non-positive lanes/block.
    """
    if config.save_trajectory or not config.early_exit:
        raise ValueError("the fused engine is forward only: save_trajectory and "
                         "early_exit = False need engine = 'xla'")
    lanes = default_lanes() if lanes is None else lanes
    if not (is_integer(lanes) and lanes >= 1):
        raise ValueError(f"lanes = {lanes!r} is invalid; allowed: int >= 1")
    if not (is_integer(block) and 1 <= block <= 10_000):
        raise ValueError(f"block = {block!r} is invalid; allowed: int in [1, 10000]")
    shape = designs.batch_shape
    flat = jax.tree.map(lambda x: jnp.reshape(x, (-1, *x.shape[len(shape):])), designs)
    result, steps, _ = _fused_jit(flat, config, int(lanes), int(block), int(unroll))
    result = jax.tree.map(lambda x: jnp.reshape(x, shape), result)
    steps = jnp.reshape(steps, shape)
    return (result, steps) if with_steps else result
