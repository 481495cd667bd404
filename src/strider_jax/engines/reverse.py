"""The reverse-mode engine: one batch, a fixed-length checkpointed scan that stops paying
once every design has ended.

The XLA engine's differentiable loop (:func:`strider_jax.physics.integrate.integrate` with
``early_exit=False``) is written for one design and ``vmap``-ped, so it runs all
``modes.n_blocks(config)`` blocks of ``Config.block_size`` RK4 steps (the whole ``t_max``
horizon plus ``switch_steps``) forward and backward, whatever the designs do. Here the
loop is over the **batch**: a ``lax.scan`` over the ``n_blocks`` blocks whose body is

$$s_{b+1} = \\begin{cases} s_b & \\text{every design of the batch has ended}\\\\
  \\mathrm{block}(s_b) & \\text{else} \\end{cases}$$

(``lax.cond`` on the batch-wide, unbatched predicate ``all(done)``; ``block`` is ``k``
``vmap``-ped RK4 steps of the contact mode, each step ``jax.checkpoint``-ed). A design
that has ended is frozen by its mode's ``step`` (:func:`strider_jax.physics.stepper.freeze`), so
skipping a block changes no result: the final states equal the XLA engine's. The scan has
a fixed length (reverse-mode differentiable); its blocks after the batch's last end cost a
predicate each, forward and backward (the transpose of ``cond`` runs only the branch
taken), so a value-and-gradient costs about ``2 + v`` forwards of the batch up to its
longest step: the forward pass, the recomputation of each block in the backward pass
(``jax.checkpoint``, when ``Config.checkpoint``: memory ~ one state per block plus one
block's states) and, step by step, the step's recomputation and transpose (``v``).
Measured on the 2-core CPU (lift-off, f64, 272 designs, a block of 25 steps, loaded
machine): the block's VJP costs 6.7 forwards of the block with each step checkpointed, 15.7
without (the residuals of 25 steps stacked: memory traffic and one slice per residual per
step), and compiles in 196 s against 439 s.

Measured again 2026-12-20 on the 2-core CPU (load 3-7, f64, lift-off, t_max 1.2 s): a
value-and-gradient of the robust problem costs 7.3-9.4 forwards of this engine at 8 starts x
17 designs (5.2-6.7 XLA early-exit forwards, 39-66 kernel-engine forwards; two runs,
docs/refine-robust.md) and 18 at 2 x 3; without the
block checkpoint (each step still checkpointed, the step inputs stacked) it was no faster
(2.66 s against 2.51 s at 2 x 3), so the cost is the steps' transposes, not the block
recomputation. The robust refinement therefore takes its gradients by forward differences
on the kernel engine by default (:func:`strider_jax.refine.constrained.difference_evaluate`).

Not ``vmap`` this engine over an outer axis: under ``vmap`` the predicate is batched and
``cond`` becomes ``select``, which runs every block again. Flatten the designs into one
batch instead (:func:`strider_jax.refine.robust.robust_batch_problem` does).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import jax
import jax.numpy as jnp

from strider_jax.core.config import Config
from strider_jax.core.design import Design
from strider_jax.core.types import State, StepResult
from strider_jax.physics import modes
from strider_jax.physics.metrics import step_result
from strider_jax.physics.model import chain_constants

__all__ = ["reverse_states", "reverse_results"]


def reverse_states(designs: Design, config: Config) -> tuple[State, State]:
    """Release and final states of a batch (traceable, reverse-mode differentiable).

    Args:
        designs: a batch, every field with one leading axis ``(B,)``, in ``config.dtype``.
        config: static settings; ``n_blocks`` blocks of ``block_size`` steps at most, each
            ``jax.checkpoint``-ed when ``config.checkpoint`` (``early_exit`` is ignored:
            the loop is always the scan).

    Returns:
        ``(start, final)`` :class:`~strider_jax.types.State`, leaves (B, ...).
    """
    mode = modes.contact_mode(config)
    consts = jax.vmap(chain_constants)(designs)
    start = jax.vmap(partial(mode.initial_state, config=config))(designs, consts)
    step = jax.vmap(partial(mode.step, config=config))
    # each RK4 step rematerialised in the backward pass too: its residuals live for one
    # step instead of being stacked over the block (measured: 2.4x faster, 2.2x faster to
    # compile, module docstring)
    one = jax.checkpoint(lambda s: step(designs, consts, s), prevent_cse=False)

    def run(state: State) -> State:
        return jax.lax.scan(lambda s, _: (one(s), None), state, None,
                            length=config.block_size)[0]

    def block(state: State, _: Any) -> tuple[State, None]:
        return jax.lax.cond(jnp.all(state.done), lambda s: s, run, state), None

    body = jax.checkpoint(block) if config.checkpoint else block
    final, _ = jax.lax.scan(body, start, None, length=modes.n_blocks(config))
    return start, final


def reverse_results(designs: Design, config: Config) -> StepResult:
    """:func:`reverse_states` and the metrics of every design, fields (B,)."""
    start, final = reverse_states(designs, config)
    return jax.vmap(partial(step_result, config=config))(designs, start, final)
