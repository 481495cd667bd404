"""Gradient refinement of the Pareto front: many scalarisations of the objectives, each a
constrained problem with every perturbed copy's margins as constraints, solved side by
side by the augmented Lagrangian of :mod:`strider_jax.refine.constrained` (issue 23, item 4).

**Scalarisation.** For ``M`` objectives ``F_i`` in minimisation form (``max`` objectives
negated, :mod:`strider_jax.analysis.front`), normalised by an ideal point ``z`` and scales ``s``
(the best value and the range over the starts' valid designs), ``f_i = (F_i - z_i) / s_i``,
each weight vector ``w`` of the simplex gives the augmented Chebyshev (achievement)
problem, written in epigraph form so that every function is smooth:

$$\\min_{u, t}\\ t + \\varrho \\sum_i w_i f_i(u) \\quad \\text{s.t.}\\quad
  t - w_i f_i(u) \\ge 0\\ \\ \\forall i, \\qquad c_r(u) \\ge 0,$$

with ``c_r`` the robust constraints of :func:`strider_jax.refine.robust.robust_problem`
(every scaled margin of the nominal design and of each of the ``S`` copies at least
``delta``, every CG on its link) and ``varrho`` the augmentation
(:attr:`FrontSettings.augmentation`, 0.01): its minimisers are Pareto optimal, not only
weakly (Wierzbicki's achievement function; Miettinen, *Nonlinear Multiobjective
Optimization*, 1999, 3.4-3.5), whatever ``z`` is. ``t`` is the last coordinate of the
solver's unit box, ``t = T_LOW + (T_HIGH - T_LOW) v``, ``v in [0, 1]``.

**Side by side.** ``K`` weight vectors (:func:`weight_vectors`: evenly spaced for two
objectives, Riesz-energy points of pymoo otherwise), each from the ``m`` starts with the
lowest achievement value (:attr:`FrontSettings.starts_per_weight`), are ``K m`` lanes of
one ``vmap`` of the solver: the weight, ideal point and scales are traced per-lane data, so
one compiled forward-mode Jacobian serves every scalarisation.

**Objectives** are the nominal design's step (the columns of a results table, as
``strider front`` reads them): any metric of :data:`~strider_jax.core.names.METRIC_NAMES`,
``impact_speed`` and ``cg_height_change_abs`` (:data:`GRADIENT_OBJECTIVES`). ``p_valid`` is
not one: robustness is the constraint, so every returned design that meets it has
``p_valid = 1``.

**Which design a lane returns**: of two points it visited, the one valid in every copy with
the lower achievement value ``max_i w_i f_i + varrho sum_i w_i f_i`` (:func:`achievement`,
the epigraph variable left out): the solver's best point (the lowest scalarised value whose
nominal design and every copy make a valid step, the constraints without ``delta``,
:func:`~strider_jax.refine.robust.validity_slack`, and the epigraph constraints met within
:data:`EPIGRAPH_SLACK`) and its last iterate (where the augmented Lagrangian ends, with the
epigraph constraints typically a little violated: an honest value needs no ``t``). Where
neither is valid, the last iterate. The **valid
robust front** is the non-dominated set of the returned designs with a valid nominal step
and ``p_valid = 1`` (:meth:`FrontRefinement.front`).

**Budget** in forward-simulation equivalents (:func:`forward_equivalents`): the starts'
evaluation (one forward of the robust problem each) plus every lane's value-and-gradient
evaluations times ``r``, the measured cost of one value-and-gradient in forwards.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.analysis.front import DEFAULT_OBJECTIVES, FrontError, Objective
from strider_jax.core.config import Config, is_integer, is_real, plain_numbers
from strider_jax.core.design import Design, validate_design
from strider_jax.core.names import METRIC_NAMES
from strider_jax.physics.simulate import simulate_step
from strider_jax.refine import constrained
from strider_jax.refine.box import start_batch
from strider_jax.refine.robust import (
    ROBUST_NAMES,
    RobustSettings,
    _margin_matrix,
    constraint_offsets,
    derivative_config,
    problem_key,
    robust_box,
    validity_slack,
)
from strider_jax.robust.objective import RobustResult, evaluate_robust
from strider_jax.robust.perturb import UnitDraws, perturb, unit_draws
from strider_jax.robust.tolerances import Tolerances

__all__ = ["GRADIENT_OBJECTIVES", "T_LOW", "T_HIGH", "EPIGRAPH_SLACK", "FrontSettings",
           "FrontRefinement", "weight_vectors", "check_gradient_objectives",
           "objective_vector", "result_objectives", "validity_violation", "chebyshev_problem",
           "robust_objectives", "cached_front_problem", "assign_starts", "achievement",
           "robust_valid",
           "normalisation", "forward_equivalents", "refine_front", "write_refined_front"]

T_LOW, T_HIGH = -1.0, 2.0
"""Range of the epigraph variable ``t`` (weighted normalised objectives: about 0..1 over the
starts, below 0 beyond their best)."""
EPIGRAPH_SLACK = 1e-3
"""Slack of the epigraph constraints ``t - w_i f_i >= 0`` in the best-point test (their
violation only misstates the scalarised value; validity is the robust constraints')."""
_CG = 4  # CG-on-link constraints of the robust problem


def _speed(r: Any) -> jax.Array:
    # hypot with the double-where fix: its gradient at (0, 0) would be NaN
    sq = r.impact_vx**2 + r.impact_vy**2
    return jnp.where(sq > 0.0, jnp.sqrt(jnp.where(sq > 0.0, sq, 1.0)), 0.0)


GRADIENT_OBJECTIVES: dict[str, Callable[[Any], jax.Array]] = {
    **{name: (lambda r, n=name: getattr(r, n)) for name in METRIC_NAMES},
    "impact_speed": _speed,
    "cg_height_change_abs": lambda r: jnp.abs(r.cg_height_change),
}
"""Objectives the gradient front can take: ``{name: StepResult -> ()}``, the same quantities
as :data:`strider_jax.analysis.front.DERIVED` and the table columns of the same names."""


def check_gradient_objectives(objectives: Sequence[Objective]) -> tuple[Objective, ...]:
    """The objectives, checked to be differentiable step quantities.

    Raises:
        FrontError: none given, a name given twice, or one that is not in
            :data:`GRADIENT_OBJECTIVES` (naming it and the allowed names).
    """
    objectives = tuple(objectives)
    if not objectives:
        raise FrontError("no objective given")
    names = [o.name for o in objectives]
    for obj in objectives:
        if not isinstance(obj, Objective):
            raise FrontError(f"objective {obj!r} is invalid; expected an Objective")
        if names.count(obj.name) > 1:
            raise FrontError(f"objective {obj.name!r} is given twice")
        if obj.name not in GRADIENT_OBJECTIVES:
            hint = (" (robustness is the constraint here: every refined design that meets it "
                    "has p_valid = 1)" if obj.name in ("p_valid", "robust_cost") else "")
            raise FrontError(f"objective {obj.name!r} cannot be refined by gradients{hint}; "
                             f"allowed: {', '.join(sorted(GRADIENT_OBJECTIVES))}")
    return objectives


def objective_vector(result: Any, objectives: Sequence[Objective]) -> jax.Array:
    """The objectives of one step in minimisation form, ``(M,)``: ``sign_i F_i(result)``."""
    return jnp.stack([o.sign * GRADIENT_OBJECTIVES[o.name](result) for o in objectives])


@dataclass(frozen=True)
class FrontSettings:
    """Static settings of :func:`refine_front`.

    Attributes:
        objectives: the ``M`` objectives (default
            :data:`strider_jax.analysis.front.DEFAULT_OBJECTIVES`).
        weights: ``K``, the number of weight vectors (scalarisations).
        starts_per_weight: ``m``, the starts each scalarisation runs from (lanes ``K m``).
        augmentation: ``varrho`` of the augmented Chebyshev function (> 0).
        robust: copies, draws, safety offset and solver settings (``solver.max_evals`` is
            the budget per lane in value-and-gradient evaluations), as for
            :func:`~strider_jax.refine.robust.refine_robust`.
    """

    objectives: tuple[Objective, ...] = DEFAULT_OBJECTIVES
    weights: int = 8
    starts_per_weight: int = 1
    augmentation: float = 0.01
    # its own default derivatives (the robust refinement's changed to differences on the
    # kernel engine, which this lane-wise problem has not been measured with)
    robust: RobustSettings = dataclasses.field(default_factory=lambda: RobustSettings(
        solver=RobustSettings().solver.replace(derivatives="reverse")))

    def __post_init__(self) -> None:
        object.__setattr__(self, "objectives", check_gradient_objectives(self.objectives))
        for name in ("weights", "starts_per_weight"):
            value = getattr(self, name)
            if not (is_integer(value) and value >= 1):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: int >= 1")
        a = self.augmentation
        if not (is_real(a) and math.isfinite(a) and a > 0.0):
            raise ValueError(f"augmentation = {a!r} is invalid; allowed: finite > 0")
        if not isinstance(self.robust, RobustSettings):
            raise ValueError(f"robust = {self.robust!r} is invalid; expected RobustSettings")
        plain_numbers(self)

    def replace(self, **changes: Any) -> FrontSettings:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def weight_vectors(n_objectives: int, k: int, seed: int = 1, floor: float = 0.01) -> np.ndarray:
    """``k`` weight vectors on the simplex, ``(k, M)``, each entry at least ``floor / M``
    (then renormalised): for ``M = 2`` evenly spaced ``(a, 1 - a)``, ``a`` from 0 to 1; for
    ``M > 2`` pymoo's Riesz s-energy points (``get_reference_directions("energy")``)."""
    if n_objectives < 1 or k < 1:
        raise ValueError(f"weight_vectors: M = {n_objectives}, k = {k}; allowed: >= 1 each")
    if n_objectives == 1:
        w = np.ones((k, 1))
    elif n_objectives == 2:
        a = np.linspace(0.0, 1.0, k) if k > 1 else np.array([0.5])
        w = np.stack([a, 1.0 - a], axis=1)
    elif k <= n_objectives:
        w = np.eye(n_objectives)[:k] if k < n_objectives else np.eye(n_objectives)
    else:
        from pymoo.util.ref_dirs import get_reference_directions

        w = np.asarray(get_reference_directions("energy", n_objectives, k, seed=seed), float)
    w = np.maximum(w, floor / n_objectives)
    return w / w.sum(axis=1, keepdims=True)


ObjectivesFun = Callable[[jax.Array, Any], tuple[jax.Array, jax.Array]]
"""``fun(u (P,), base) -> (F (M,) minimisation form, c (C,) >= 0 when met)``."""


def chebyshev_problem(objectives_fun: ObjectivesFun, augmentation: float
                      ) -> constrained.Fun:
    """The epigraph augmented Chebyshev problem (module docstring) of ``objectives_fun``,
    for :mod:`strider_jax.refine.constrained`.

    Returns:
        ``fun(x (P + 1,), aux) -> (f (), c (C + M,))`` with ``aux = (base, w (M,), z (M,),
        s (M,))`` per lane: ``x[:P]`` the design's unit box, ``x[P]`` the unit ``t``;
        ``c`` the constraints of ``objectives_fun`` then ``t - w_i f_i``.
    """

    def fun(x: jax.Array, aux: Any) -> tuple[jax.Array, jax.Array]:
        base, w, z, s = aux
        values, c = objectives_fun(x[:-1], base)
        g = w * (values - z) / s
        t = T_LOW + (T_HIGH - T_LOW) * x[-1]
        return t + augmentation * jnp.sum(g), jnp.concatenate([c, t - g])

    return fun


def robust_objectives(box: Any, tolerances: Tolerances, draws: UnitDraws, config: Config,
                      settings: RobustSettings, objectives: Sequence[Objective]
                      ) -> ObjectivesFun:
    """``fun(u, base) -> (F, c)``: the nominal design's objectives in minimisation form
    ``(M,)`` and the robust constraints ``(7 (S + 1) + 4,)`` of
    :func:`~strider_jax.refine.robust.robust_problem` (same layout and offsets)."""
    offsets = jnp.asarray(constraint_offsets(settings), config.dtype)
    step = partial(simulate_step, config=config)
    objectives = tuple(objectives)

    def fun(u: jax.Array, base: Design) -> tuple[jax.Array, jax.Array]:
        design = box.apply(base, u)
        copies = perturb(design, tolerances, draws)
        both = jax.tree.map(lambda x, y: jnp.concatenate([jnp.asarray(x)[None], y]),
                            design, copies)
        everything = jax.vmap(step)(both).result
        nominal = jax.tree.map(lambda x: x[0], everything)
        cg = (design.length - design.cg) / 0.01  # the robust problem's CG scale [m]
        c = jnp.concatenate([jnp.ravel(_margin_matrix(everything)), cg]) - offsets
        return objective_vector(nominal, objectives), c

    return fun


@functools.lru_cache(maxsize=8)
def cached_front_problem(box: Any, tolerances: Tolerances, config: Config, settings: RobustSettings,
            objectives: tuple[Objective, ...], augmentation: float
            ) -> tuple[ObjectivesFun, constrained.Fun, Callable[..., Any]]:
    """``(objectives_fun, problem, forward)``: :func:`robust_objectives`, its
    :func:`chebyshev_problem` and ``jit(vmap(objectives_fun))`` (a batched forward of the
    robust problem, ``(u (B, P), base (B,)) -> (F (B, M), c (B, C))``), one set per argument
    set, so compiled programs are reused across calls."""
    draws = unit_draws(settings.samples, settings.seed, config.dtype)
    objectives_fun = robust_objectives(box, tolerances, draws, config, settings, objectives)
    forward = jax.jit(jax.vmap(objectives_fun))
    return objectives_fun, chebyshev_problem(objectives_fun, augmentation), forward


def result_objectives(result: Any, objectives: Sequence[Objective]) -> np.ndarray:
    """The objectives of a batch of step results (fields (N,)) in minimisation form,
    ``(N, M)`` float64 (host)."""
    cols = [o.sign * np.asarray(GRADIENT_OBJECTIVES[o.name](result), float)
            for o in objectives]
    return np.stack(cols, axis=-1)


def validity_violation(robust: RobustResult) -> np.ndarray:
    """How far each design is from a valid step in every copy, ``(N,)`` >= 0: the sum over
    the nominal design and its copies of the scaled negative margins
    ``sum max(0, -m_sj / s_j)`` (0 where every margin is > 0; a CG off its link is refused
    before, by :func:`~strider_jax.core.design.validate_design`)."""
    from strider_jax.core.names import MARGIN_NAMES
    from strider_jax.robust.objective import MARGIN_SCALES

    total = 0.0
    for name in MARGIN_NAMES:
        nominal = np.asarray(getattr(robust.nominal, name), float) / MARGIN_SCALES[name]
        copies = np.asarray(getattr(robust.copies, name), float) / MARGIN_SCALES[name]
        total = total + np.maximum(0.0, -nominal) + np.sum(np.maximum(0.0, -copies), axis=-1)
    return np.where(np.isfinite(total), total, np.inf)


def achievement(values: np.ndarray, weights: np.ndarray, z: np.ndarray, s: np.ndarray,
                augmentation: float) -> np.ndarray:
    """The augmented Chebyshev value ``max_i w_i f_i + varrho sum_i w_i f_i``,
    ``f = (F - z) / s``, of objectives ``values`` (L, M) under ``weights`` (L, M), (L,)."""
    g = np.asarray(weights, float) * (np.asarray(values, float) - z) / s
    return g.max(axis=-1) + augmentation * g.sum(axis=-1)


def robust_valid(robust: RobustResult) -> np.ndarray:
    """A valid nominal step and every copy valid (``p_valid = 1``), (N,) bool."""
    return np.asarray(robust.nominal.valid, bool) & (np.asarray(robust.p_valid, float) >= 1.0)


def normalisation(values: np.ndarray, feasible: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Ideal point ``z`` and scales ``s`` (M,) from the starts' objectives ``values`` (N, M)
    (minimisation form): the best value and the range over the ``feasible`` starts (all
    finite ones where none is), ``s`` at least ``1e-3 max(1, |z|)``."""
    values = np.asarray(values, float)
    finite = np.all(np.isfinite(values), axis=1)
    pool = values[finite & feasible] if np.any(finite & feasible) else values[finite]
    if not len(pool):
        raise ValueError("no start has finite objectives")
    z = pool.min(axis=0)
    s = np.maximum(pool.max(axis=0) - z, 1e-3 * np.maximum(1.0, np.abs(z)))
    return z, s


def assign_starts(values: np.ndarray, violation: np.ndarray, weights: np.ndarray,
                  z: np.ndarray, s: np.ndarray, m: int, penalty: float = 10.0
                  ) -> np.ndarray:
    """For each weight vector the ``m`` starts with the lowest
    ``max_i w_i f_i + penalty * violation``, ``(K, m)`` start indices (``m`` at most N;
    non-finite starts last).

    Raises:
        ValueError: ``m < 1``, or ``violation`` not one value for each of the N starts.
    """
    if m < 1:
        raise ValueError(f"m = {m!r} is invalid; allowed: an integer >= 1")
    if np.shape(violation) != np.shape(values)[:1]:
        raise ValueError(f"violation has shape {np.shape(violation)}; expected "
                         f"{np.shape(values)[:1]}, one value a start")
    f = (np.asarray(values, float) - z) / s
    score = np.max(weights[:, None, :] * f[None], axis=-1) + penalty * np.asarray(violation)
    score = np.where(np.isfinite(score), score, np.inf)
    m = min(m, f.shape[0])
    return np.argsort(score, axis=1, kind="stable")[:, :m]


def forward_equivalents(evaluations: Any, ratio: float, start_forwards: int = 0) -> float:
    """The budget used, in forward-simulation equivalents of the robust problem:
    ``start_forwards + ratio * sum(evaluations)`` (``ratio`` = ``r``, one value-and-gradient
    in forwards).

    Raises:
        ValueError: a negative or non-finite ``ratio`` or evaluation count.
    """
    ev = np.asarray(evaluations, float)
    if not (math.isfinite(ratio) and ratio >= 0.0) or np.any(~np.isfinite(ev) | (ev < 0)):
        raise ValueError(f"forward_equivalents: ratio = {ratio!r}, evaluations must be finite "
                         ">= 0")
    return float(start_forwards + ratio * ev.sum())


@dataclass(frozen=True)
class FrontRefinement:
    """Outcome of :func:`refine_front` for ``L = K m`` lanes.

    Attributes:
        box: the free parameters and their bounds.
        objectives: the ``M`` objectives.
        weights: per lane its weight vector, (L, M); ``start_index``: its start, (L,).
        ideal, scale: ``z`` and ``s`` (M,), minimisation form.
        solver: the :class:`~strider_jax.refine.constrained.ALResult` (``u`` of size P + 1).
        start, final: the starts (N,) and the returned designs (L,).
        start_values: the starts' objectives, minimisation form, (N, M).
        start_robust: :func:`~strider_jax.robust.objective.evaluate_robust` of the starts.
        final_robust: :func:`~strider_jax.robust.objective.evaluate_robust` of ``final``
            (same draws).
        source: per lane ``feasible`` (a valid robust point was visited) or ``last``.
        config, settings, tolerances: as used (``config`` the differentiable one).
        wall_s: wall time including compilation and the final evaluation [s].
    """

    box: Any
    objectives: tuple[Objective, ...]
    weights: np.ndarray
    start_index: np.ndarray
    ideal: np.ndarray
    scale: np.ndarray
    solver: constrained.ALResult
    start: Design
    final: Design
    start_values: np.ndarray
    start_robust: RobustResult
    final_robust: RobustResult
    source: np.ndarray
    config: Config
    settings: FrontSettings
    tolerances: Tolerances
    wall_s: float

    @property
    def start_forwards(self) -> int:
        """Forward evaluations of the robust problem spent on the starts (one each)."""
        return int(self.start_values.shape[0])

    @property
    def robust_valid(self) -> np.ndarray:
        """Returned designs with a valid nominal step and every copy valid, (L,) bool."""
        return robust_valid(self.final_robust)

    def forward_equivalents(self, ratio: float) -> float:
        """The budget used, with ``r = ratio`` (:func:`forward_equivalents`)."""
        return forward_equivalents(self.solver.evaluations, ratio, self.start_forwards)

    def table(self) -> Any:
        """One row per lane, a results table: ``design_id`` (the lane), every parameter,
        every metric, ``valid``, ``failure``, ``p_valid``, ``robust_cost``, ``mean_cost``,
        ``penalty``, then ``robust_valid``, ``weight_<objective>``, ``start_index``,
        ``stop``, ``kkt``, ``evaluations``, ``source``."""
        import pandas as pd

        from strider_jax.core.design import design_to_columns
        from strider_jax.core.names import MARGIN_NAMES
        from strider_jax.tables.frames import failure_categorical
        from strider_jax.tables.masks import valid_from_margins

        r = self.final_robust
        n = len(self.source)
        data: dict[str, Any] = {"design_id": np.arange(n, dtype=np.int64)}
        data.update({k: np.broadcast_to(np.asarray(v, float), (n,)).copy()
                     for k, v in design_to_columns(self.final).items()})
        for name in METRIC_NAMES:
            data[name] = np.asarray(getattr(r.nominal, name), float)
        data["valid"] = np.asarray(valid_from_margins(
            {m: data[m] for m in MARGIN_NAMES}), bool)
        data["failure"] = failure_categorical(np.asarray(r.nominal.failure))
        for name in ("p_valid", "robust_cost", "mean_cost", "penalty"):
            data[name] = np.asarray(getattr(r, name), float)
        data["robust_valid"] = self.robust_valid
        for j, obj in enumerate(self.objectives):
            data[f"weight_{obj.name}"] = self.weights[:, j]
        data["start_index"] = self.start_index.astype(np.int64)
        data["stop"] = self.solver.stop_labels
        data["kkt"] = self.solver.kkt.astype(float)
        data["evaluations"] = self.solver.evaluations.astype(np.int64)
        data["source"] = self.source
        return pd.DataFrame(data)

    def front(self) -> Any:
        """The valid robust front: :func:`strider_jax.analysis.front.pareto_front` of the returned
        designs with a valid nominal step and ``p_valid = 1`` (hypervolume against the
        front module's fixed reference point).

        Raises:
            FrontError: no returned design is valid in every copy.
        """
        from strider_jax.analysis.front import pareto_front

        table = self.table()
        robust = table[table["robust_valid"]]
        return pareto_front(robust, self.objectives, where="the refined designs valid in "
                            "every copy", axes=self.box.names)


def _take(design: Design, index: np.ndarray) -> Design:
    return jax.tree.map(lambda x: jnp.asarray(x)[index], design)


def refine_front(starts: Design, names: Sequence[str] = ROBUST_NAMES,
                 bounds: Mapping[str, tuple[float, float]] | None = None,
                 config: Config | None = None, tolerances: Tolerances | None = None,
                 settings: FrontSettings | None = None,
                 log: Callable[[str], None] | None = None) -> FrontRefinement:
    """Refine the Pareto front of valid robust steps from N starts (module docstring).

    Args:
        starts: start designs (N,) (a single design is one start).
        names: free parameters (default :data:`~strider_jax.refine.robust.ROBUST_NAMES`).
        bounds: ``{name: (lo, hi)}`` overrides of
            :func:`~strider_jax.refine.robust.robust_box`.
        config: simulation settings (forward mode runs through the early-exit loop).
        tolerances: the bands (default :class:`~strider_jax.robust.tolerances.Tolerances`).
        settings: the front's settings (objectives, weights, robust and solver settings).
        log: progress callback.

    Raises:
        FrontError: an objective that cannot be refined by gradients.
        ValueError: bad settings, names, bounds or starts: before compiling.
    """
    t0 = time.perf_counter()
    settings = settings or FrontSettings()
    tolerances = tolerances or Tolerances()
    if not isinstance(tolerances, Tolerances):
        raise ValueError(f"tolerances = {tolerances!r} is invalid; expected a Tolerances")
    rs = settings.robust
    starts = start_batch(starts)
    validate_design(starts)
    box = robust_box(names, bounds, starts)
    grad_config = derivative_config(config, rs.solver.derivatives)
    grad_config.check_runtime()
    dtype = grad_config.dtype
    starts = starts.astype(dtype)
    objectives = settings.objectives
    # the solver settings do not change the problem
    _, problem, _ = cached_front_problem(box, tolerances, grad_config, problem_key(rs),
                                         objectives, float(settings.augmentation))
    forward_config = (config or Config()).replace(early_exit=True, save_trajectory=False)

    # the starts: one forward each (the nominal design and its copies), for the
    # normalisation and the assignment
    draws = unit_draws(rs.samples, rs.seed, dtype)

    def robust_of(design: Design) -> RobustResult:
        return evaluate_robust(design, tolerances, config=forward_config,
                               cvar_alpha=rs.cvar_alpha, weight=rs.weight, draws=draws,
                               seed=rs.seed)

    u0 = np.clip(box.to_unit(box.values(starts)), 0.0, 1.0)
    start_robust = robust_of(starts)
    values = result_objectives(start_robust.nominal, objectives)
    violation = validity_violation(start_robust)
    z, s = normalisation(values, violation <= 0.0)
    m_obj = len(objectives)
    w = weight_vectors(m_obj, settings.weights)
    index = assign_starts(values, violation, w, z, s, settings.starts_per_weight)
    k, m = index.shape
    lane_start = index.ravel()
    lane_w = np.repeat(w, m, axis=0)
    g0 = lane_w * (values[lane_start] - z) / s
    v0 = np.clip((np.max(g0, axis=1) - T_LOW) / (T_HIGH - T_LOW), 0.0, 1.0)
    x0 = np.concatenate([u0[lane_start], v0[:, None]], axis=1)
    base = _take(starts, lane_start)
    aux = (base, jnp.asarray(lane_w, dtype), jnp.broadcast_to(jnp.asarray(z, dtype), lane_w.shape),
           jnp.broadcast_to(jnp.asarray(s, dtype), lane_w.shape))
    if log is not None:
        log(f"front: {k} scalarisations x {m} start(s) = {k * m} lanes over "
            f"{', '.join(o.text() for o in objectives)}; S = {rs.samples}")
    lane_slack = np.concatenate([validity_slack(rs), np.full(m_obj, EPIGRAPH_SLACK)])
    res = constrained.minimize(problem, jnp.asarray(x0, dtype), aux, rs.solver, log=log,
                               slack=lane_slack)
    # two candidates per lane, both visited: the best point under the solver's test and
    # the last iterate; the last one is taken where it is valid in every copy and its
    # achievement value (honest: the epigraph variable left out) is lower
    best = np.where(res.feasible_found[:, None], res.best_u, res.u)[:, :-1]
    last = res.u[:, :-1]
    best_robust = robust_of(box.apply(base, jnp.asarray(best, dtype)))
    last_robust = robust_of(box.apply(base, jnp.asarray(last, dtype)))
    aug = float(settings.augmentation)

    def value(r: RobustResult) -> np.ndarray:
        v = achievement(result_objectives(r.nominal, objectives), lane_w, z, s, aug)
        return np.where(np.isfinite(v), v, np.inf)

    take_last = robust_valid(last_robust) & (~robust_valid(best_robust)
                                             | (value(last_robust) < value(best_robust)))
    chosen = np.where(take_last[:, None], last, best)
    source = np.where(take_last | ~res.feasible_found, "last", "feasible").astype(str)
    final = box.apply(base, jnp.asarray(chosen, dtype))
    final_robust = robust_of(final)
    return FrontRefinement(box=box, objectives=objectives, weights=lane_w,
                           start_index=lane_start, ideal=z, scale=s, solver=res,
                           start=starts, final=final, start_values=values,
                           start_robust=start_robust, final_robust=final_robust,
                           source=source, config=grad_config,
                           settings=settings, tolerances=tolerances,
                           wall_s=time.perf_counter() - t0)


_MANIFEST, _CHUNK = "manifest.json", "chunk-00000000.parquet"


def write_refined_front(ref: FrontRefinement, out: str | Path,
                        settings: Mapping[str, Any]) -> dict[str, Path]:
    """Write a refinement of the front to ``out`` for the readers of tables:

    * a results directory of one chunk (``manifest.json``, ``chunks/``, ``records/``,
      every lane a row with ``p_valid`` and ``robust_cost``), which ``strider front out``
      reads like a sweep (``--objective p_valid:max`` included);
    * ``front.parquet`` and ``front.json`` (:func:`strider_jax.analysis.front.write_front`): the
      valid robust front, which ``strider crosscheck --model 3d --from out`` runs in 3D;
      not written where no design is valid in every copy;
    * ``refine_front.parquet``: :meth:`FrontRefinement.table` (weights, stops, budget).

    Args:
        ref: the refinement.
        out: the directory (created).
        settings: the flat simulation settings (``dt``, ``t_max``, ``contact``,
            ``control_hold``, ``precision``), stored for the readers.

    Returns:
        ``{"table", "results", "front"}`` paths (``front`` absent where not written).
    """
    import pyarrow as pa

    from strider_jax.analysis.front import FrontError, write_front
    from strider_jax.core.design import PARAM_NAMES
    from strider_jax.sweep import store as results

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = ref.table()
    paths = {"table": out / "refine_front.parquet"}
    table.assign(failure=table["failure"].astype(str)).to_parquet(paths["table"], index=False)
    n = len(table)
    dtype = np.dtype(ref.config.dtype)
    precision = settings.get("precision", ref.config.precision.value)
    spec = {"kind": "refine-front", "objectives": [o.text() for o in ref.objectives],
            "names": list(ref.box.names), "n": n, "settings": dict(settings)}
    spec_hash = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()
                               ).hexdigest()
    meta = {"spec_hash": spec_hash, "precision": precision, "chunk": 0, "start": 0,
            "stop": n, "rows": n, "invalid": 0}
    params = {p: table[p].to_numpy(dtype) for p in PARAM_NAMES}
    metrics = {m: table[m].to_numpy(dtype) for m in METRIC_NAMES}
    codes = np.asarray(ref.final_robust.nominal.failure, np.int64)
    chunk = results.chunk_table(table["design_id"].to_numpy(), params, metrics, codes, meta,
                                dtype)
    schema_meta = chunk.schema.metadata
    for name in results.ROBUST_COLUMNS:
        chunk = chunk.append_column(name, pa.array(table[name].to_numpy(dtype)))
    chunk = chunk.replace_schema_metadata(schema_meta)
    path = results.chunk_path(out, 0)
    results.write_chunk(chunk, path)
    config = ref.config.replace(early_exit=True)
    manifest = {
        "format": results.FORMAT, "name": "refine-front",
        "description": "strider refine --method front: one row per scalarisation lane",
        "source": None, "spec_hash": spec_hash, "axes": list(ref.box.names), "n_designs": n,
        "chunk": n, "n_chunks": 1, "precision": precision,
        "config": {**config.to_dict(), **dict(settings)},
        "objectives": spec["objectives"], "created": results.now(), "finished": results.now(),
        "status": "complete", "counts": {"rows": n, "valid": int(table["valid"].sum()),
                                         "robust_valid": int(table["robust_valid"].sum())},
        "chunks": {"0": json.loads(results.record_path(path).read_text())},
    }
    results.write_json(manifest, out / _MANIFEST)
    paths["results"] = out / _MANIFEST
    try:
        front = ref.front()
    except FrontError:
        return paths
    paths["front"] = write_front(front, out, settings)
    return paths
