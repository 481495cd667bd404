"""Gradient refinement: many box-constrained starts at once, in one vmapped optax loop.

**Objective.** Every optimisation here minimises, per design, the scalar

$$F(\\theta) = a\\,J(\\theta) + \\sum_k b_k\\,m_k(\\theta) + \\sum_k c_k\\,(m_k(\\theta) - t_k)^2,$$

with ``J`` the Table 1 cost (:mod:`strider_jax.physics.cost`, or the failure penalty), ``m_k`` the
step metrics in :data:`~strider_jax.physics.metrics.METRIC_NAMES` order and ``(a, b, c, t)`` an
:class:`Objective`. Refinement uses ``a = 1``; calibration ``c_k = 1 / (2 sigma_k^2)``
(weighted least squares); a Jacobian row ``b = e_k``. The weights are traced, so one
compiled reverse-mode program (:func:`value_and_gradient`: ``jax.value_and_grad`` of
:func:`~strider_jax.physics.simulate.simulate_step` under ``vmap``, ``Config(early_exit=False)``,
each block of RK4 steps ``jax.checkpoint``-ed) serves all of them; it compiles once per
``(Config, chunk)``. Forward mode (:func:`values_and_jacobian`, ``jax.jacfwd`` along the
box's free parameters, the early exit on) gives ``F`` and any metrics with their Jacobian
in one pass: calibration uses it, and :func:`minimize` for boxes of up to
:data:`~strider_jax.refine.loop.FORWARD_MAX_PARAMS` free parameters (``derivatives="auto"``;
``"reverse"`` or ``"forward"`` choose).

**Box.** The free parameters ``theta_j in [lo_j, hi_j]`` (:class:`Box`, a
:class:`strider_jax.core.params.Box`) are optimised in
normalised coordinates ``u_j = (theta_j - lo_j) / (hi_j - lo_j) in [0, 1]``, so one step
size fits lengths, gains and angles, by *projection*: a trial point is
``u' = clip(u + alpha d, 0, 1)`` for the optimiser's direction ``d`` (shortened to
``||d||_inf <= max_step``) and a per-start step multiplier ``alpha``. Components at a
bound whose gradient points outward are removed from the gradient handed to the optimiser
(the reduced gradient), and convergence is measured by the projected-gradient norm
``||u - clip(u - dF/du, 0, 1)||_inf``.

**Steps.** ``adam``: ``d = -lr * adam(g)``; every feasible trial is accepted (the best
feasible point visited is kept). ``lbfgs``: ``d = -P g`` from :func:`optax.scale_by_lbfgs`
with Armijo backtracking (``alpha`` halves on each rejected trial and doubles, up to 1,
on each accepted one; every trial is one evaluation);
the memory is reset when a step is not a descent direction or violates the curvature
condition ``s^T y > 0``. A trial that fails (any :class:`~strider_jax.Failure` other than
``ok``, a CG outside its link, a non-finite value or gradient) is rejected: the start keeps
its point and optimiser state and halves ``alpha``. Each start stops on its own
(:class:`Stop`); a stopped start is frozen while the others go on.

Modules, one concept each: :mod:`~strider_jax.refine.objective` (``F`` and its gradient),
:mod:`~strider_jax.refine.box` (free parameters, default bounds, random starts),
:mod:`~strider_jax.refine.loop` (the optimiser loop), :mod:`~strider_jax.refine.refinement`
(the cost refinement), :mod:`~strider_jax.refine.tables` (result tables),
:mod:`~strider_jax.refine.robust` (robust refinement with the margins as constraints,
:func:`refine_robust`), :mod:`~strider_jax.refine.constrained` (its augmented-Lagrangian
solver; also the one of :mod:`strider_jax.analysis.front_refinement`, the Pareto front
by scalarisations), :mod:`~strider_jax.refine.starts` (starts from a sweep),
:mod:`~strider_jax.refine.files` (the files a refinement writes); the figure is
:func:`strider_jax.plots.refine.convergence_figure`. The namespace is lazy (PEP 562): each
name loads its module on first use.
"""

from __future__ import annotations

from strider_jax import lazy_namespace

_EXPORTS: dict[str, str] = {
    "PAPER_BOUNDS": "strider_jax.refine.box",
    "Box": "strider_jax.refine.box",
    "default_bounds": "strider_jax.refine.box",
    "make_box": "strider_jax.refine.box",
    "parse_bounds": "strider_jax.refine.box",
    "parse_names": "strider_jax.refine.box",
    "random_starts": "strider_jax.refine.box",
    "RefineSettings": "strider_jax.refine.loop",
    "Run": "strider_jax.refine.loop",
    "Stop": "strider_jax.refine.stop",
    "minimize": "strider_jax.refine.loop",
    "COST_TERMS": "strider_jax.refine.objective",
    "Evaluation": "strider_jax.refine.objective",
    "Objective": "strider_jax.refine.objective",
    "default_chunk": "strider_jax.refine.objective",
    "forward_config": "strider_jax.refine.objective",
    "gradient_config": "strider_jax.refine.objective",
    "value_and_gradient": "strider_jax.refine.objective",
    "values_and_jacobian": "strider_jax.refine.objective",
    "Refinement": "strider_jax.refine.refinement",
    "refine": "strider_jax.refine.refinement",
    "convergence_frame": "strider_jax.refine.tables",
    "refinement_summary": "strider_jax.refine.tables",
    "refinement_table": "strider_jax.refine.tables",
    # the figure is defined with the plots (a public name of this package since issue 9)
    "convergence_figure": "strider_jax.plots.refine",
}
"""Public name -> the module that defines it (and each of :data:`_ROBUST_NAMES`:
:mod:`strider_jax.refine.robust`, which pulls in the robust objective and the solver)."""

_ROBUST_NAMES = (
    "ROBUST_NAMES",
    "ROBUST_BOUNDS",
    "RobustSettings",
    "RobustRefinement",
    "robust_problem",
    "cached_problem",
    "robust_batch_problem",
    "cached_batch_problem",
    "robust_problems",
    "derivative_config",
    "constraint_offsets",
    "validity_slack",
    "problem_key",
    "robust_box",
    "refine_robust",
    "starts_by_robust_cost",
    "random_valid_starts",
    "robust_refinement_table",
    "robust_convergence_frame",
    "best_summary",
    "robust_refinement_summary",
)

__all__ = [
    "COST_TERMS",
    "PAPER_BOUNDS",
    "Box",
    "Evaluation",
    "Objective",
    "Refinement",
    "RefineSettings",
    "Run",
    "Stop",
    "convergence_figure",
    "convergence_frame",
    "default_bounds",
    "default_chunk",
    "gradient_config",
    "make_box",
    "minimize",
    "parse_bounds",
    "parse_names",
    "random_starts",
    "refine",
    "refinement_summary",
    "refinement_table",
    "value_and_gradient",
    *_ROBUST_NAMES,
]


__getattr__, __dir__ = lazy_namespace(
    __name__, {**_EXPORTS, **dict.fromkeys(_ROBUST_NAMES, "strider_jax.refine.robust")})
