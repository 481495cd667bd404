"""The robust objective of designs under tolerances: ``p_valid`` and ``robust_cost`` over
perturbed copies (pure; the sweep and the robust refinement both use it).

For each of ``N`` designs, ``S`` perturbed copies (:mod:`strider_jax.robust.tolerances`, common
random numbers) are simulated in one ``vmap``-ped call, together with the ``N`` nominal
designs. Per copy ``s`` of design ``n``:

$$c_{ns} = J_{ns} + w \\sum_j h(-m_{nsj} / s_j), \\qquad
  h(x) = 0\\ (x \\le 0),\\ x^2/2\\ (0 < x \\le 1),\\ x - 1/2\\ (x > 1)$$

with ``J`` the copy's raw Table 1 cost (the sum of its four terms, also where the step
failed: never the flat ``failure_penalty``, which would jump where a copy fails), ``m_j``
the signed margins of :class:`~strider_jax.physics.metrics.StepResult` and ``s_j`` their scales
(:data:`MARGIN_SCALES`). ``h`` is zero on a valid copy, continuous with a continuous
derivative at the boundary (a Huber hinge: quadratic for a violation within one scale,
linear beyond, so one wildly failing copy does not dominate). Then

- ``p_valid`` = the fraction of the ``S`` copies whose step is ``valid``;
- ``robust_cost`` = the mean of ``c_ns`` over the copies, or with ``cvar_alpha < 1`` its
  conditional value at risk: the mean of the ``ceil(alpha S)`` largest ``c_ns``.

Both are continuous in the design wherever the margins and the raw terms are, so a copy
turning invalid moves ``robust_cost`` by no jump; ``p_valid`` jumps by ``1/S``.
:func:`robust_objective` is the pure single-design function for ``jax.grad``;
:func:`evaluate_robust` the batched evaluation;
:class:`~strider_jax.robust.settings.RobustSettings` the settings both take (the sweep
spec's ``[robust]`` table, the robust refinement's base).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import Config
from strider_jax.core.design import Design, validate_design
from strider_jax.core.names import MARGIN_NAMES
from strider_jax.core.types import StepResult
from strider_jax.physics.simulate import simulate, simulate_step
from strider_jax.robust.perturb import UnitDraws, perturb, unit_draws
from strider_jax.robust.settings import check_cvar, check_weight
from strider_jax.robust.tolerances import Tolerances

__all__ = [
    "DEFAULT_SAMPLES",
    "MARGIN_NAMES",
    "MARGIN_SCALES",
    "RobustResult",
    "aggregate",
    "copy_costs",
    "evaluate_robust",
    "hinge",
    "robust_objective",
]


DEFAULT_SAMPLES = 64
"""Perturbed copies per design by default."""


MARGIN_SCALES: dict[str, float] = {
    "margin_release": 0.01,
    "margin_floor": 0.005,
    "margin_clearance": 0.005,
    "margin_ahead": 0.01,
    "margin_upright": 1.0,
    "margin_fall": 0.05,
    "margin_time": 0.05,
}
"""Scale ``s_j`` of each margin in the penalty, in the margin's unit (m, deg or s): a
violation of one scale costs ``w / 2`` (a 5 mm dip below the floor, 1 deg past the lean
limit, 50 ms past ``t_max``)."""


def hinge(x: jax.Array) -> jax.Array:
    """Huber hinge ``h(x)``: 0 for x <= 0, ``x^2/2`` up to 1, ``x - 1/2`` beyond; C^1."""
    pos = jnp.maximum(x, 0.0)
    return jnp.where(pos <= 1.0, 0.5 * pos**2, pos - 0.5)


def copy_costs(result: StepResult, failure_penalty: float, weight: float = 1.0,
               scales: Mapping[str, float] = MARGIN_SCALES) -> tuple[jax.Array, jax.Array]:
    """Raw Table 1 cost ``J`` and margin penalty ``P`` of each copy, shapes as ``result``.

    A non-finite raw cost (never expected: the terms are finite at the frozen state)
    becomes ``failure_penalty``.
    """
    raw = result.cost_ratio + result.cost_velocity + result.cost_cg + result.cost_stride
    raw = jnp.where(jnp.isfinite(raw), raw, failure_penalty)
    penalty = jnp.zeros_like(raw)
    for name, scale in scales.items():
        margin = getattr(result, name)
        penalty = penalty + hinge(-jnp.nan_to_num(margin, nan=-1e3 * scale) / scale)
    return raw, weight * penalty


def aggregate(costs: jax.Array, cvar_alpha: float = 1.0) -> jax.Array:
    """Mean over the last (copy) axis, or the mean of its ``ceil(alpha S)`` largest values."""
    n = costs.shape[-1]
    k = max(1, math.ceil(cvar_alpha * n - 1e-9))
    if k >= n:
        return jnp.mean(costs, axis=-1)
    return jnp.mean(jnp.sort(costs, axis=-1)[..., n - k:], axis=-1)


def robust_objective(design: Design, draws: UnitDraws, tolerances: Tolerances, config: Config,
                     cvar_alpha: float = 1.0, weight: float = 1.0
                     ) -> tuple[jax.Array, jax.Array]:
    """``(robust_cost, p_valid)`` of one design (no batch axis); pure and traceable.

    For ``jax.grad`` use ``Config(early_exit=False)`` (reverse-mode needs the scan loop).
    ``p_valid`` is piecewise constant (zero gradient).
    """
    copies = perturb(design, tolerances, draws)
    sol = jax.vmap(partial(simulate_step, config=config))(copies)
    raw, penalty = copy_costs(sol.result, config.failure_penalty, weight)
    valid = jnp.asarray(sol.result.valid, dtype=raw.dtype)
    return aggregate(raw + penalty, cvar_alpha), jnp.mean(valid)


@dataclass(frozen=True)
class RobustResult:
    """Robustness of ``N`` designs (host NumPy arrays).

    Attributes:
        p_valid: fraction of valid copies, (N,) [-].
        robust_cost: mean (or CVaR) of the copies' cost plus penalty, (N,) [-].
        mean_cost: mean raw Table 1 cost of the copies, (N,) [-].
        penalty: mean margin penalty of the copies, (N,) [-].
        nominal: the unperturbed designs' results, fields (N,).
        copies: the copies' results, fields (N, S).
        samples: copies per design ``S``.
        seed: seed of the unit draws.
        cvar_alpha: the CVaR level (1 = mean).
        tolerances: the bands used.
    """

    p_valid: np.ndarray
    robust_cost: np.ndarray
    mean_cost: np.ndarray
    penalty: np.ndarray
    nominal: StepResult
    copies: StepResult
    samples: int
    seed: int
    cvar_alpha: float
    tolerances: Tolerances

    def margin_summary(self) -> dict[str, dict[str, np.ndarray]]:
        """``{margin: {"nominal", "min", "mean", "p"}}``, each (N,): the nominal design's
        margin, the worst and mean copy's, and the fraction of copies where it is > 0."""
        out = {}
        for name in MARGIN_NAMES:
            copies = np.asarray(getattr(self.copies, name), dtype=float)
            out[name] = {"nominal": np.asarray(getattr(self.nominal, name), dtype=float),
                         "min": copies.min(axis=-1), "mean": copies.mean(axis=-1),
                         "p": (copies > 0.0).mean(axis=-1)}
        return out


def evaluate_robust(design: Design, tolerances: Tolerances | None = None,
                    samples: int = DEFAULT_SAMPLES, seed: int = 0, config: Config | None = None,
                    cvar_alpha: float = 1.0, weight: float = 1.0,
                    draws: UnitDraws | None = None) -> RobustResult:
    """``p_valid`` and ``robust_cost`` of a design or a batch ``(N,)``.

    One jitted, ``vmap``-ped call simulates the ``N`` nominal designs and their ``N S``
    copies together.

    Args:
        design: one design (treated as N = 1) or a batch (N,).
        tolerances: the bands (default :class:`Tolerances`).
        samples: copies per design ``S`` >= 1 (ignored when ``draws`` is given).
        seed: seed of the unit draws (with ``draws`` given: the seed they were drawn with,
            for the record).
        config: static settings (default ``Config()``).
        cvar_alpha: CVaR level in (0, 1]; 1 = the mean over the copies.
        weight: penalty weight ``w`` >= 0.
        draws: the unit draws to use (default ``unit_draws(samples, seed)``).

    Raises:
        ValueError: bad ``samples``, ``seed``, ``cvar_alpha``, ``weight`` or tolerances, or
            an invalid design: checked before anything compiles.
    """
    tolerances = Tolerances() if tolerances is None else tolerances
    if not isinstance(tolerances, Tolerances):
        raise ValueError(f"tolerances = {tolerances!r} is invalid; expected a Tolerances")
    cvar_alpha = check_cvar(cvar_alpha)
    weight = check_weight(weight)
    config = config or Config()
    config.check_runtime()
    validate_design(design)
    if draws is None:
        draws = unit_draws(samples, seed, config.dtype)
    samples = draws.samples
    batch = design if design.batch_shape else jax.tree.map(lambda x: jnp.asarray(x)[None], design)
    if len(batch.batch_shape) != 1:
        raise ValueError(f"evaluate_robust takes one design or a batch (N,); got batch shape "
                         f"{batch.batch_shape}")
    batch = batch.astype(config.dtype)
    n = batch.batch_shape[0]
    copies = perturb(batch, tolerances, draws)
    flat = jax.tree.map(lambda x, c: jnp.concatenate([x, c.reshape(n * samples, *c.shape[2:])]),
                        batch, copies)
    result = jax.tree.map(np.asarray, simulate(flat, config).result)
    nominal = jax.tree.map(lambda x: x[:n], result)
    per_copy = jax.tree.map(lambda x: x[n:].reshape(n, samples), result)
    raw, penalty = copy_costs(per_copy, config.failure_penalty, weight)
    robust = np.asarray(aggregate(jnp.asarray(raw + penalty), cvar_alpha))
    valid = np.asarray(per_copy.valid, dtype=bool)
    out = RobustResult(p_valid=valid.mean(axis=-1), robust_cost=robust,
                       mean_cost=np.asarray(raw).mean(axis=-1),
                       penalty=np.asarray(penalty).mean(axis=-1), nominal=nominal,
                       copies=per_copy, samples=samples, seed=int(seed), cvar_alpha=cvar_alpha,
                       tolerances=tolerances)
    return out
