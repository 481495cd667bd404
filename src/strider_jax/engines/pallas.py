"""A Pallas kernel with the whole time loop inside: one program per block of designs.

``pl.pallas_call`` over a grid of ``B / block`` programs; each loads its block of designs
(their chain constants and release states, flattened to one (block, width) array), runs
the contact mode's own step function (``vmap`` over the block's designs) in a
``lax.while_loop`` until every design of the block has ended, and writes the final states.
So each block of designs, not the whole batch, runs as long as its slowest design, and
the state stays inside the kernel for the whole loop (registers or shared memory on a
GPU) instead of going through device memory at every XLA loop iteration.

Status (2026-12-15): correct in ``interpret=True`` mode (on the CPU; tested against the
XLA engine in ``tests/test_fused.py``). Its real GPU lowering (Triton, the default of
``pallas_call`` on CUDA) has not been run: it is tried by ``python -m
benchmarks.pallas_check --check 64`` in ``benchmarks/gpu_session.sh``. The step works
on per-design arrays of 3, 4, 6, 8 and 10 entries, concatenations, selects, small matrix
products and a cumulative sum; Triton wants power-of-two block shapes and has no general
concatenate, so a failure there is expected and the message names the first operation
that does not lower; the remedy is a scalar (structure-of-arrays) form of the step.
"""

from __future__ import annotations

import math
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config, is_integer
from strider_jax.core.design import Design
from strider_jax.core.types import StepResult
from strider_jax.physics.metrics import step_result
from strider_jax.physics.model import chain_constants
from strider_jax.physics.modes import contact_mode, n_steps

__all__ = ["simulate_pallas"]


def _flatten(tree: Any, n: int) -> tuple[jax.Array, Any]:
    """Leaves (n, ...) as one (n, width) array of the floating dtype, and how to undo it."""
    leaves, treedef = jax.tree.flatten(tree)
    dtype = jnp.result_type(*[x for x in leaves if jnp.issubdtype(x.dtype, jnp.floating)])
    cols = [jnp.reshape(x, (n, -1)).astype(dtype) for x in leaves]
    meta = (treedef, [(x.shape[1:], x.dtype) for x in leaves])
    return jnp.concatenate(cols, axis=1), meta


def _unflatten(flat: jax.Array, meta: Any) -> Any:
    treedef, specs = meta
    n, leaves, at = flat.shape[0], [], 0
    for shape, dtype in specs:
        size = math.prod(shape)
        x = flat[:, at:at + size]
        leaves.append((x > 0.5 if dtype == jnp.bool_ else x.astype(dtype)).reshape(n, *shape))
        at += size
    return jax.tree.unflatten(treedef, leaves)


@partial(jax.jit, static_argnames=("config", "block", "interpret"))
def _pallas_jit(designs: Design, config: Config, block: int, interpret: bool) -> StepResult:
    from jax.experimental import pallas as pl

    mode = contact_mode(config)
    init_fn, step_fn = mode.initial_state, mode.step
    (n,) = designs.batch_shape
    consts = jax.vmap(chain_constants)(designs)
    start = jax.vmap(partial(init_fn, config=config))(designs, consts)
    pad = -n % block
    padded = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, 0)]),
                          (designs, consts, start))
    flat, meta = _flatten(padded, n + pad)
    _, state_meta = _flatten(start, n)
    width, state_width = flat.shape[1], sum(math.prod(s) for s, _ in state_meta[1])
    step = jax.vmap(partial(step_fn, config=config))

    def kernel(x_ref: Any, o_ref: Any) -> None:
        design, const, state = _unflatten(x_ref[...], meta)

        def cond(s: Any) -> jax.Array:
            return ~jnp.all(s.done) & (jnp.max(s.step) < n_steps(config))

        final = jax.lax.while_loop(cond, lambda s: step(design, const, s), state)
        o_ref[...] = _flatten(final, block)[0]

    out = pl.pallas_call(
        kernel,
        out_shape=jax.ShapeDtypeStruct((n + pad, state_width), flat.dtype),
        grid=((n + pad) // block,),
        in_specs=[pl.BlockSpec((block, width), lambda i: (i, 0))],
        out_specs=pl.BlockSpec((block, state_width), lambda i: (i, 0)),
        interpret=interpret,
    )(flat)
    final = _unflatten(out[:n], state_meta)
    return jax.vmap(partial(step_result, config=config))(designs, start, final)


def simulate_pallas(designs: Design, config: Config, block: int = 128,
                    interpret: bool | None = None) -> StepResult:
    """Simulate a batch (B,) of designs with the Pallas kernel (forward only).

    Args:
        designs: leading axis (B,), in ``config.dtype``.
        config: static settings (no trajectory).
        block: designs per kernel program.
        interpret: Pallas interpret mode (default: on the CPU, which has no lowering).
    """
    if config.save_trajectory or not config.early_exit:
        raise ValueError("the Pallas kernel is forward only: save_trajectory and "
                         "early_exit = False need engine = 'xla'")
    if not (is_integer(block) and block >= 1):
        raise ValueError(f"block = {block!r} is invalid; allowed: int >= 1")
    if interpret is None:
        interpret = jax.default_backend() == "cpu"
    return _pallas_jit(designs, config, block, interpret)
