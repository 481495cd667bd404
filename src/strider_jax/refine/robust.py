"""Robust refinement: minimise ``robust_cost`` subject to every perturbed copy making a valid
step, by gradients, from many starts at once (issue 15).

**Problem.** For each start, over the free parameters ``theta`` in their box (normalised to
``u in [0, 1]^P``, :class:`strider_jax.refine.Box`):

$$\\min_u\\ R(u) = \\mathrm{robust\\_cost}(\\theta(u)) \\quad \\text{s.t.}\\quad
  \\frac{m_{sj}(\\theta(u))}{s_j} - \\delta \\ge 0 \\ \\ \\forall s \\in \\{0..S\\},\\ j, \\qquad
  \\frac{l_i - c_i}{0.01\\,\\mathrm{m}} \\ge 0,$$

with ``R`` of :func:`strider_jax.robust.objective.robust_objective` (mean, or CVaR, over the ``S``
perturbed copies of the raw Table 1 cost plus the Huber-hinge margin penalty; common
random numbers, so every start sees the same copies), ``m_sj`` the seven signed margins of
the nominal design (``s = 0``) and of each copy, ``s_j`` their scales
(:data:`~strider_jax.robust.objective.MARGIN_SCALES`) and ``delta`` a safety offset
(:attr:`RobustSettings.margin_offset`, default 0.05 scales: e.g. 0.25 mm of clearance,
0.05 deg of upright margin; 0 for ``margin_floor``, which lift-off contact holds at the
constant ``penetration_tol``). A point meeting every constraint has ``p_valid = 1`` and a
valid nominal step. The last constraints keep each CG on its link.

**Method.** The augmented Lagrangian of :mod:`strider_jax.refine.constrained` (PHR, projected
quasi-Newton on the box): every trial's value by the fastest forward engine
(:func:`robust_batch_problem` with ``engine="forward"``), and for an accepted trial the
Jacobian of ``(f, c)`` by forward differences on that engine (``P + 1`` forwards in one
call; default) or one reverse pass of ``L`` through the batch engine
(:mod:`strider_jax.engines.reverse`), whatever the number of constraints ``7 (S + 1) + 4``
(``derivatives``, :class:`RobustSettings`): a failed or invalid trial still has
finite margins and a gradient, so the iterate moves back along the boundary instead of
stopping at it. Each
start stops on its KKT residual (``kkt``) or its evaluation budget (``budget``).

**Which design a start returns.** The visited point with the lowest ``R`` whose nominal
design and every copy make a valid step, every CG on its link (the constraints without their
safety offset ``delta``: ``m_sj > 0``, :func:`validity_slack`); where none was, the last
iterate; and where that is not a valid step but the start was, the start itself. So
:attr:`RobustRefinement.best` is a valid design whenever a start was valid.

**Starts** come from a sweep's (or a robustness table's, or an earlier refinement's) best
designs, re-ranked by ``robust_cost`` (:func:`starts_by_robust_cost`), or from random box
points whose nominal step is valid (:func:`random_valid_starts`).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.batching import pad_rows, padded_size, take_rows
from strider_jax.core.config import Config, check_count, is_real
from strider_jax.core.design import PARAM_NAMES, Design, validate_design
from strider_jax.core.names import MARGIN_NAMES
from strider_jax.core.types import StepResult
from strider_jax.physics.simulate import simulate, simulate_step
from strider_jax.refine import _ROBUST_NAMES, constrained
from strider_jax.refine.box import start_batch
from strider_jax.robust.objective import (
    MARGIN_SCALES,
    RobustResult,
    aggregate,
    copy_costs,
    evaluate_robust,
)
from strider_jax.robust.perturb import UnitDraws, perturb, unit_draws
from strider_jax.robust.settings import RobustSettings as ObjectiveSettings
from strider_jax.robust.tolerances import Tolerances

# the names are listed once, in the package (which loads this module on first use of one)
__all__ = list(_ROBUST_NAMES)

ROBUST_NAMES: tuple[str, ...] = ("l3", "l4", "c4", "k", "shank_angle0_deg", "cg_offset")
"""Free parameters by default: the paper's three lengths, the rotator gain and the release
pose."""

ROBUST_BOUNDS: dict[str, tuple[float, float]] = {
    "l3": (0.5, 1.5),
    "l4": (0.8, 1.5),
    "c4": (0.1, 0.75),
    "k": (1.0, 10.0),
    "shank_angle0_deg": (-20.0, 0.0),
    "cg_offset": (-0.1, 0.15),
}
"""Default boxes of :data:`ROBUST_NAMES` (issue 14's Sobol sample; ``cg_offset`` the range
where Table 2 steps at all, docs/liftoff.md section 3); other names take
:func:`strider_jax.refine.default_bounds`."""

_CG_SCALE = 0.01  # m, scale of the CG-on-link constraint
_N_LINKS = 4  # stance, pelvis, thigh, shank: one CG-on-link constraint each
# the offset applies to every margin but margin_floor: under lift-off contact the swing foot
# never dips, so margin_floor is the constant penetration_tol (fp64 1e-6 m), valid but never
# 0.05 scales away from its boundary
_OFFSET_MASK = np.array([0.0 if n == "margin_floor" else 1.0 for n in MARGIN_NAMES])


@dataclass(frozen=True)
class RobustSettings(ObjectiveSettings):
    """Static settings of :func:`refine_robust`: the robust objective's
    (:class:`strider_jax.robust.settings.RobustSettings`: ``samples``, ``seed``,
    ``cvar_alpha``, ``weight``) and the refinement's own.

    Attributes:
        margin_offset: ``delta``, the constraints ask ``m / s >= delta`` [scales], >= 0.
        solver: the augmented-Lagrangian settings (``max_evals`` is the budget per start in
            evaluations: every trial's value, and a gradient for each accepted one);
            ``derivatives = differences`` by default: forward differences of ``(f, c)``
            from ``P + 1`` forwards of the kernel engine in one call (on the 2-core CPU
            5-6x less wall time per gradient than the reverse pass and no reverse program
            to compile; docs/refine-robust.md); ``reverse`` is one reverse pass through the
            batch engine (:mod:`strider_jax.engines.reverse`), whatever ``P`` and ``S``;
            ``forward`` ``P`` tangents through the XLA loop.
    """

    margin_offset: float = 0.05
    solver: constrained.ALSettings = dataclasses.field(
        default_factory=lambda: constrained.ALSettings(tol=1e-4, max_evals=60,
                                                       derivatives="differences"))

    def __post_init__(self) -> None:
        super().__post_init__()
        value = self.margin_offset
        if not (is_real(value) and math.isfinite(value) and value >= 0.0):
            raise ValueError(f"margin_offset = {value!r} is invalid; allowed: finite >= 0")
        if not isinstance(self.solver, constrained.ALSettings):
            raise ValueError(f"solver = {self.solver!r} is invalid; expected ALSettings")

    def replace(self, **changes: Any) -> RobustSettings:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def robust_box(names: Sequence[str] = ROBUST_NAMES,
               bounds: Mapping[str, tuple[float, float]] | None = None,
               base: Design | None = None) -> Any:
    """A box of ``names``: ``bounds`` where given, else :data:`ROBUST_BOUNDS`, else
    :func:`strider_jax.refine.default_bounds`."""
    from strider_jax.refine import make_box

    names = tuple(names)
    merged = {n: ROBUST_BOUNDS[n] for n in names if n in ROBUST_BOUNDS}
    merged.update(bounds or {})
    return make_box(names, merged, base)


def _margin_matrix(result: Any) -> jax.Array:
    """Margins ``(..., 7)`` in MARGIN_NAMES order, divided by their scales."""
    return jnp.stack([getattr(result, n) / MARGIN_SCALES[n] for n in MARGIN_NAMES], axis=-1)


def robust_problem(box: Any, tolerances: Tolerances, draws: UnitDraws, config: Config,
                   settings: RobustSettings) -> Callable[[jax.Array, Design],
                                                         tuple[jax.Array, jax.Array]]:
    """``fun(u, base) -> (robust_cost, c)`` of one start for :mod:`strider_jax.refine.constrained`.

    ``c`` is ``(7 (S + 1) + 4,)``: the scaled margins minus ``delta`` of the nominal design
    and of each copy, then ``(l_i - c_i) / 0.01 m``. For reverse mode ``config`` needs
    ``early_exit=False`` (:func:`derivative_config`).
    """
    cvar, weight = settings.cvar_alpha, settings.weight
    offsets = jnp.asarray(constraint_offsets(settings), config.dtype)
    step = partial(simulate_step, config=config)

    def fun(u: jax.Array, base: Design) -> tuple[jax.Array, jax.Array]:
        design = box.apply(base, u)
        copies = perturb(design, tolerances, draws)
        # the nominal design and its S copies in one vmapped simulation (one traced program)
        both = jax.tree.map(lambda x, y: jnp.concatenate([jnp.asarray(x)[None], y]),
                            design, copies)
        everything = jax.vmap(step)(both).result
        result = jax.tree.map(lambda x: x[1:], everything)
        raw, penalty = copy_costs(result, config.failure_penalty, weight)
        cg = (design.length - design.cg) / _CG_SCALE
        c = jnp.concatenate([jnp.ravel(_margin_matrix(everything)), cg]) - offsets
        return aggregate(raw + penalty, cvar), c

    return fun


def robust_batch_problem(box: Any, tolerances: Tolerances, draws: UnitDraws, config: Config,
                         settings: RobustSettings, engine: str = "reverse"
                         ) -> Callable[[jax.Array, Design], tuple[jax.Array, jax.Array]]:
    """:func:`robust_problem` for N starts at once: ``fun(u (N, P), base (N,)) -> (f (N,),
    c (N, 7 (S + 1) + 4))``, the ``N (S + 1)`` designs in one batch.

    ``engine``: ``reverse`` runs the batch through :func:`strider_jax.engines.reverse.
    reverse_results` (traceable; reverse-mode differentiable; its scan stops paying once
    the whole batch has ended); ``forward`` through :func:`strider_jax.physics.simulate.simulate`
    (host-side: ``config.engine``, ``auto`` the fastest forward engine; values only).
    """
    from strider_jax.engines.reverse import reverse_results

    cvar, weight = settings.cvar_alpha, settings.weight
    offsets = jnp.asarray(constraint_offsets(settings), config.dtype)

    def designs_of(u: jax.Array, base: Design) -> tuple[Design, Design]:
        design = box.apply(base, u)
        copies = perturb(design, tolerances, draws)
        both = jax.tree.map(lambda x, y: jnp.concatenate([jnp.asarray(x)[:, None], y], axis=1),
                            design, copies)
        return design, jax.tree.map(lambda x: x.reshape(-1, *x.shape[2:]), both)

    def finish(design: Design, flat: StepResult) -> tuple[jax.Array, jax.Array]:
        n = design.batch_shape[0]
        everything = jax.tree.map(lambda x: x.reshape(n, -1), flat)
        result = jax.tree.map(lambda x: x[:, 1:], everything)
        raw, penalty = copy_costs(result, config.failure_penalty, weight)
        cg = (design.length - design.cg) / _CG_SCALE
        margins = _margin_matrix(everything).reshape(n, -1)
        return aggregate(raw + penalty, cvar), jnp.concatenate([margins, cg], axis=-1) - offsets

    if engine == "reverse":
        def fun(u: jax.Array, base: Design) -> tuple[jax.Array, jax.Array]:
            design, flat = designs_of(u, base)
            return finish(design, reverse_results(flat, config))

        return fun
    if engine != "forward":
        raise ValueError(f"engine = {engine!r} is invalid; allowed: reverse|forward")
    build = jax.jit(designs_of)
    post = jax.jit(finish)

    def values(u: jax.Array, base: Design) -> tuple[jax.Array, jax.Array]:
        # build and post compile for a few padded batch sizes (the differences' batch
        # follows the starts in need); the simulation runs the real rows only
        k = u.shape[0]
        m = padded_size(k)
        design, flat = build(*pad_rows((u, base), m))
        per = jax.tree.leaves(flat)[0].shape[0] // m  # the nominal design and its copies
        result = simulate(take_rows(flat, k * per), config, validate=False).result
        f, c = take_rows(post(design, pad_rows(result, m * per)), k)
        return jnp.asarray(f), jnp.asarray(c)

    return values


def constraint_offsets(settings: RobustSettings) -> np.ndarray:
    """The offsets ``(7 (S + 1) + 4,)`` of :func:`robust_problem`'s constraints, ``c = g -
    offsets``: ``delta`` for each scaled margin of the nominal design and of each copy but
    ``margin_floor``, 0 for ``margin_floor`` and the 4 CG distances."""
    per_margin = settings.margin_offset * _OFFSET_MASK
    return np.concatenate([np.tile(per_margin, settings.samples + 1), np.zeros(_N_LINKS)])


def validity_slack(settings: RobustSettings) -> np.ndarray:
    """Per-constraint slack ``(7 (S + 1) + 4,)`` under which a point of
    :func:`robust_problem` makes valid steps: ``c_sj >= -(delta - 1e-9)`` is ``m_sj / s_j >=
    1e-9 > 0`` for the offset margins, ``c >= 0`` for ``margin_floor`` and the CGs."""
    return np.maximum(constraint_offsets(settings) - 1e-9, 0.0)


def derivative_config(config: Config | None, derivatives: str) -> Config:
    """The simulation settings for ``derivatives``: reverse mode needs the fixed-horizon
    scan (``early_exit=False``, :func:`strider_jax.refine.gradient_config`); forward mode
    runs through the early-exit loop as given; differences are forwards of the fastest
    forward engine (``early_exit=True``)."""
    from strider_jax.refine import gradient_config

    if derivatives == "reverse":
        return gradient_config(config)
    if derivatives == "differences":  # forwards only: the fastest forward engine
        return (config or Config()).replace(early_exit=True, save_trajectory=False)
    return (config or Config()).replace(save_trajectory=False)


def problem_key(settings: RobustSettings) -> RobustSettings:
    """``settings`` with the solver settings reset: what :func:`cached_problem` depends on."""
    return settings.replace(solver=constrained.ALSettings())


@functools.lru_cache(maxsize=8)
def cached_problem(box: Any, tolerances: Tolerances, config: Config,
                   settings: RobustSettings) -> Callable[[jax.Array, Design],
                                                         tuple[jax.Array, jax.Array]]:
    """:func:`robust_problem` with the draws of ``settings``, one function object per
    argument set (so its compiled evaluation is reused across calls)."""
    draws = unit_draws(settings.samples, settings.seed, config.dtype)
    return robust_problem(box, tolerances, draws, config, settings)


@functools.lru_cache(maxsize=8)
def cached_batch_problem(box: Any, tolerances: Tolerances, config: Config,
                         settings: RobustSettings, engine: str = "reverse"
                         ) -> Callable[[jax.Array, Design], tuple[jax.Array, jax.Array]]:
    """:func:`robust_batch_problem` with the draws of ``settings``, one function object per
    argument set (its compiled programs are shared by every caller: the benchmark that
    times them and :func:`refine_robust`)."""
    draws = unit_draws(settings.samples, settings.seed, config.dtype)
    return robust_batch_problem(box, tolerances, draws, config, settings, engine)


@dataclass(frozen=True)
class RobustRefinement:
    """Outcome of :func:`refine_robust` for N starts.

    Attributes:
        box: the free parameters and their bounds.
        solver: the :class:`~strider_jax.refine.constrained.ALResult`.
        start, final: start and returned designs (N,) (module docstring: which design).
        start_robust, final_robust: :func:`~strider_jax.robust.objective.evaluate_robust` of them
            (the same draws).
        source: per start, where ``final`` comes from: ``feasible``, ``last`` or ``start``.
        config: the (differentiable) simulation settings; settings: the refinement's.
        tolerances: the tolerance bands.
        wall_s: wall time including compilation and the final evaluations [s].
    """

    box: Any
    solver: constrained.ALResult
    start: Design
    final: Design
    start_robust: RobustResult
    final_robust: RobustResult
    source: np.ndarray
    config: Config
    settings: RobustSettings
    tolerances: Tolerances
    wall_s: float

    @property
    def valid(self) -> np.ndarray:
        """Nominal validity of the final designs, (N,) bool."""
        return np.asarray(self.final_robust.nominal.valid, bool)

    @property
    def best(self) -> int | None:
        """The start whose final design is best: valid nominal steps first, then the lowest
        ``robust_cost``; None if no final design is finite."""
        cost = np.asarray(self.final_robust.robust_cost, float)
        if not np.any(np.isfinite(cost)):
            return None
        key = np.where(np.isfinite(cost), cost, np.inf)
        order = np.lexsort((key, ~self.valid))
        return int(order[0])


def robust_problems(box: Any, tolerances: Tolerances, config: Config | None, key: Any,
                    derivatives: str) -> tuple[Callable, Callable, bool]:
    """The robust problem's value-only program and the one its derivatives come from.

    Returns ``(values, fun, batched)``: ``values`` on the fastest forward engine (the
    line-search trials'; ``early_exit``, no trajectory), ``fun`` the program ``derivatives``
    (``differences``, ``reverse`` or ``forward``) differentiates (``values`` itself for
    forward differences), and whether ``fun`` takes every start in one batched call.
    """
    forward = (config or Config()).replace(early_exit=True, save_trajectory=False)
    values = cached_batch_problem(box, tolerances, forward, key, "forward")
    if derivatives == "differences":
        return values, values, True
    grad_config = derivative_config(config, derivatives)
    if derivatives != "forward":
        return values, cached_batch_problem(box, tolerances, grad_config, key), True
    return values, cached_problem(box, tolerances, grad_config, key), False


def refine_robust(starts: Design, names: Sequence[str] = ROBUST_NAMES,
                  bounds: Mapping[str, tuple[float, float]] | None = None,
                  config: Config | None = None, tolerances: Tolerances | None = None,
                  settings: RobustSettings | None = None,
                  log: Callable[[str], None] | None = None) -> RobustRefinement:
    """Lower ``robust_cost`` of N starts subject to valid steps of every copy (module doc).

    Args:
        starts: start designs (N,) (a single design is one start).
        names: free parameters (default :data:`ROBUST_NAMES`); any design field by name.
        bounds: ``{name: (lo, hi)}`` overrides of :func:`robust_box`.
        config: simulation settings (made differentiable).
        tolerances: the bands (default :class:`~strider_jax.robust.tolerances.Tolerances`).
        settings: refinement settings.
        log: progress callback.

    Raises:
        ValueError: bad settings, names or bounds, or an invalid start: before compiling.
    """
    t0 = time.perf_counter()
    settings = settings or RobustSettings()
    tolerances = tolerances or Tolerances()
    if not isinstance(tolerances, Tolerances):
        raise ValueError(f"tolerances = {tolerances!r} is invalid; expected a Tolerances")
    starts = start_batch(starts)
    validate_design(starts)
    box = robust_box(names, bounds, starts)
    grad_config = derivative_config(config, settings.solver.derivatives)
    grad_config.check_runtime()
    dtype = grad_config.dtype
    starts = starts.astype(dtype)
    u0 = np.clip(box.to_unit(box.values(starts)), 0.0, 1.0)
    start = box.apply(starts, jnp.asarray(u0, dtype))
    draws = unit_draws(settings.samples, settings.seed, dtype)
    key = problem_key(settings)
    forward = (config or Config()).replace(early_exit=True, save_trajectory=False)
    values, fun, batched = robust_problems(box, tolerances, config, key,
                                           settings.solver.derivatives)
    res = constrained.minimize(fun, jnp.asarray(u0, dtype), starts, settings.solver, log=log,
                               slack=validity_slack(settings), batched=batched, values=values)

    def robust_of(design: Design) -> RobustResult:
        return evaluate_robust(design, tolerances, config=forward, cvar_alpha=settings.cvar_alpha,
                               weight=settings.weight, draws=draws, seed=settings.seed)

    start_robust = robust_of(start)
    chosen = np.where(res.feasible_found[:, None], res.best_u, res.u)
    source = np.where(res.feasible_found, "feasible", "last").astype(object)
    final = box.apply(starts, jnp.asarray(chosen, dtype))
    final_robust = robust_of(final)
    start_valid = np.asarray(start_robust.nominal.valid, bool)
    back = start_valid & ~np.asarray(final_robust.nominal.valid, bool)
    if np.any(back):
        chosen = np.where(back[:, None], u0, chosen)
        source = np.where(back, "start", source)
        final = box.apply(starts, jnp.asarray(chosen, dtype))
        final_robust = robust_of(final)
    return RobustRefinement(box=box, solver=res, start=start, final=final,
                            start_robust=start_robust, final_robust=final_robust,
                            source=np.asarray(source, dtype=str), config=grad_config,
                            settings=settings, tolerances=tolerances,
                            wall_s=time.perf_counter() - t0)


def starts_by_robust_cost(candidates: Design, n: int, tolerances: Tolerances | None = None,
                          config: Config | None = None,
                          settings: RobustSettings | None = None
                          ) -> tuple[Design, np.ndarray]:
    """The ``n`` candidates with the lowest ``robust_cost`` (valid nominal steps first);
    all of them, so ordered, where there are fewer.

    Returns:
        ``(designs (min(n, N),), their indices in candidates)``.

    Raises:
        ValueError: ``n`` not an integer >= 1.
    """
    n = check_count(n, "n")
    settings = settings or RobustSettings()
    candidates = start_batch(candidates, "candidates")
    res = evaluate_robust(candidates, tolerances, settings.samples, settings.seed, config,
                          settings.cvar_alpha, settings.weight)
    order = np.lexsort((res.robust_cost, ~np.asarray(res.nominal.valid, bool)))[:n]
    return jax.tree.map(lambda x: x[order], candidates), order


def random_valid_starts(box: Any, base: Design, n: int, seed: int = 0,
                        config: Config | None = None, tries: int = 8,
                        batch: int = 256) -> Design:
    """``n`` uniform points of the box (over the single design ``base``) whose nominal step
    is valid, each with every CG on its link.

    Raises:
        ValueError: fewer than ``n`` found in ``tries`` batches of ``batch`` points.
    """
    config = (config or Config()).replace(early_exit=True, save_trajectory=False)
    if base.batch_shape:
        base = jax.tree.map(lambda x: x[0], base)
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    for _ in range(tries):
        u = rng.uniform(size=(batch, box.size))
        design = box.apply(jax.tree.map(lambda x: jnp.broadcast_to(x, (batch, *jnp.shape(x))),
                                        base.astype(config.dtype)), jnp.asarray(u, config.dtype))
        inside = np.all(np.asarray(design.cg) <= np.asarray(design.length), axis=-1)
        valid = np.asarray(simulate(design, config).result.valid, bool) & inside
        found.extend(u[valid])
        if len(found) >= n:
            break
    if len(found) < n:
        raise ValueError(f"found {len(found)} valid designs in {tries * batch} random box "
                         f"points, fewer than the {n} starts asked for: widen the box or start "
                         "from a sweep")
    u = np.asarray(found[:n])
    stacked = jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))),
                           base.astype(config.dtype))
    return box.apply(stacked, jnp.asarray(u, config.dtype))


def robust_refinement_table(ref: RobustRefinement, design_id: Any | None = None) -> Any:
    """One row per start: the columns of :func:`strider_jax.refine.refinement_table` that
    apply (``start_<p>``/``final_<p>`` for every parameter, ``start_<c>``/``final_<c>`` for
    the cost and its terms, ``start_failure``, ``failure``, ``iterations``, ``pg_norm`` (the
    KKT residual), ``stop``, ``improved``, ``best``), plus ``start_robust_cost``,
    ``final_robust_cost``, ``start_p_valid``, ``final_p_valid``, ``start_valid``, ``valid``,
    ``final_<margin>`` (nominal) and ``final_<margin>_min`` (worst copy), ``kkt``,
    ``evaluations`` (trials), ``gradients``, ``outer`` and ``source``.
    """
    import pandas as pd

    from strider_jax.refine.stop import CONSTRAINED
    from strider_jax.refine.tables import best_flag, start_final_columns, stop_categorical

    res = ref.solver
    n = len(res.stop)
    s, f = ref.start_robust, ref.final_robust
    data = start_final_columns(ref.start, ref.final, s.nominal, f.nominal, design_id)
    data["start_robust_cost"] = np.asarray(s.robust_cost, float)
    data["final_robust_cost"] = np.asarray(f.robust_cost, float)
    data["start_p_valid"] = np.asarray(s.p_valid, float)
    data["final_p_valid"] = np.asarray(f.p_valid, float)
    data["start_valid"] = np.asarray(s.nominal.valid, bool)
    data["valid"] = np.asarray(f.nominal.valid, bool)
    for name, stats in f.margin_summary().items():
        data[f"final_{name}"] = stats["nominal"]
        data[f"final_{name}_min"] = stats["min"]
    data["iterations"] = res.iterations.astype(np.int64)
    data["evaluations"] = res.evaluations.astype(np.int64)
    data["gradients"] = res.gradients.astype(np.int64)
    data["outer"] = res.outer.astype(np.int64)
    data["kkt"] = res.kkt.astype(float)
    data["pg_norm"] = res.kkt.astype(float)
    data["stop"] = stop_categorical(res.stop_labels, CONSTRAINED)
    data["source"] = ref.source
    data["improved"] = data["valid"] & (data["final_robust_cost"] < data["start_robust_cost"])
    data["best"] = best_flag(n, ref.best)
    return pd.DataFrame(data)


def robust_convergence_frame(ref: RobustRefinement) -> Any:
    """The solver log in long form: ``step``, ``start_id``, ``value`` (robust cost at the
    iterate), ``best_value`` (running minimum), ``pg_norm`` (KKT residual) and
    ``max_violation`` (largest scaled constraint violation)."""
    import pandas as pd

    from strider_jax.refine.tables import step_start_columns

    h = ref.solver.history
    best = np.minimum.accumulate(np.where(np.isfinite(h["f"]), h["f"], np.inf), axis=0)
    return pd.DataFrame({
        **step_start_columns(*h["f"].shape),
        "value": h["f"].ravel().astype(float), "best_value": best.ravel().astype(float),
        "pg_norm": h["kkt"].ravel().astype(float),
        "max_violation": h["max_violation"].ravel().astype(float),
    })


def best_summary(table: Any, index: int, names: Sequence[str]) -> dict[str, Any]:
    """The JSON ``best`` record of ``strider refine --method constrained``: the keys of the
    cost method (``start_id``, ``design_id``, ``cost``, ``start_cost``, ``terms``,
    ``design``, ``start_design``, ``iterations``, ``pg_norm``, ``stop``, ``failure``) with
    ``design``/``start_design`` holding every parameter (release pose included), plus
    ``valid``, ``p_valid``, ``robust_cost``, ``start_robust_cost``, ``start_p_valid``,
    ``margins`` ``{name: {nominal, min}}``, ``kkt``, ``evaluations``, ``free`` (the names)."""
    from strider_jax.refine.tables import best_record

    row = table.iloc[index]
    return {
        **best_record(row, PARAM_NAMES),
        "free": list(names),
        "kkt": float(row["kkt"]), "evaluations": int(row["evaluations"]),
        "valid": bool(row["valid"]), "p_valid": float(row["final_p_valid"]),
        "start_p_valid": float(row["start_p_valid"]),
        "robust_cost": float(row["final_robust_cost"]),
        "start_robust_cost": float(row["start_robust_cost"]),
        "margins": {m: {"nominal": float(row[f"final_{m}"]), "min": float(row[f"final_{m}_min"])}
                    for m in MARGIN_NAMES},
    }


def robust_refinement_summary(ref: RobustRefinement, table: Any,
                              names: Sequence[str]) -> dict[str, Any]:
    """The JSON summary of a robust refinement (``strider refine --method constrained``):
    the method, the box, counts over the starts (ok, valid, improved, stops), the best
    start (:func:`best_summary`, or None) and one record per start; ``table`` is
    :func:`robust_refinement_table`'s."""
    best = ref.best
    return {
        "method": "constrained",
        "optimizer": "augmented_lagrangian",
        "params": list(names),
        "bounds": ref.box.bounds(),
        "samples": ref.settings.samples,
        "starts": int(len(table)),
        "ok_starts": int((table["start_failure"] == "ok").sum()),
        "valid_starts": int(table["start_valid"].sum()),
        "valid": int(table["valid"].sum()),
        "improved": int(table["improved"].sum()),
        "stops": {k: int(v) for k, v in table["stop"].value_counts().items()},
        "best": None if best is None else best_summary(table, best, names),
        "per_start": [
            {"start_id": int(r["start_id"]), "design_id": int(r["design_id"]),
             "valid": bool(r["valid"]), "p_valid": float(r["final_p_valid"]),
             "robust_cost": float(r["final_robust_cost"]),
             "start_robust_cost": float(r["start_robust_cost"]), "stop": str(r["stop"]),
             "kkt": float(r["kkt"]), "evaluations": int(r["evaluations"])}
            for _, r in table.iterrows()],
    }
