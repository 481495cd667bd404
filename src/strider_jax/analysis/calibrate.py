"""Calibration: fit unknown model parameters to measured or published step metrics.

Weighted least squares over the free parameters ``theta`` (a :class:`~strider_jax.refine.Box`),

$$F(\\theta) = \\tfrac12 \\sum_k r_k^2,\\qquad r_k = \\frac{m_k(\\theta) - t_k}{\\sigma_k},$$

with ``m_k`` a step metric (:data:`~strider_jax.physics.metrics.METRIC_NAMES`), ``t_k`` its target
and ``sigma_k`` its uncertainty, minimised by the refinement machinery
(:func:`strider_jax.refine.minimize`: several starts in one vmapped optax loop, box by
projection, only ``ok`` steps accepted). The uncertainty of the fit comes from the
Jacobian ``J_kj = dm_k / dtheta_j`` at the fit (forward mode: one forward pass carrying
the free parameters' tangents gives every row, as it gives the fit's gradients):

$$\\mathrm{Cov}(\\theta) = (J^T W J)^{-1},\\quad W = \\mathrm{diag}(\\sigma_k^{-2}),\\qquad
\\mathrm{stderr}_j = \\sqrt{\\mathrm{Cov}_{jj}},$$

the linearised propagation of the target uncertainties (not rescaled by the residuals;
``chi2`` and ``dof`` are reported beside it). A parameter at a bound of its box is
reported in ``at_bound``: its standard error then describes the unconstrained model.

By default ``sigma_k`` is half a unit in the last digit of the target as written
(:func:`rounding_sigma`: ``0.733`` -> ``0.0005``), the rounding uncertainty of a
published number.

**Physical fit.** The optimiser accepts every ``ok`` step; the fit is the ok start with the
lowest ``chi2``. A fit is ``physical`` when

- ``valid``: the fitted step is a valid step;
- ``within_sigma``: every ``|m_k - t_k| <= sigma_k`` (with the default rounding sigma: the
  fitted metric rounds to the published number);
- ``inertia_physical``: every link inertia is reachable with its mass, CG and length,
  ``0 < I_i <= m_i c_i (l_i - c_i)`` (all the mass at the two ends of the link; a slender
  rod has ``m l^2 / 12``, so ``inertia_scale <= 12 c_i (l_i - c_i) / l_i^2``: 1.92 for the
  Table 2 thigh, 2.62 for its shank).

With ``require_valid`` (``strider calibrate --valid``) a best fit that is not a valid step
(docs/model.md, *Valid step*) is followed by a constrained fit, ``min F`` subject to every
margin ``>= VALID_MARGIN`` (SLSQP), from the best fit (and, unless that run ends at a valid
stationary point, from the valid point of lowest ``F`` among the starts and end points):
the best fit among the valid steps (a local one).

Under lift-off contact the default box of ``shank_angle0_deg`` is :data:`LIFTOFF_BOUNDS`
(a trailing shank: valid lift-off steps of Table 2 release at -16 .. -14 deg, and at -20
.. -14 deg over inertia_scale 0.75 .. 4).
"""

from __future__ import annotations

import dataclasses
import decimal
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import MODEL_KEYS, Config, Contact, is_integer
from strider_jax.core.design import Design, default_design, stack_designs, validate_design
from strider_jax.core.failure import Failure
from strider_jax.core.names import MARGIN_NAMES, METRIC_NAMES, metric_range_error
from strider_jax.core.settings import parse_number, split_assignment
from strider_jax.refine import (
    Box,
    Objective,
    RefineSettings,
    Run,
    default_chunk,
    make_box,
    minimize,
)
from strider_jax.refine.objective import forward_config, values_and_jacobian

__all__ = [
    "LIFTOFF_BOUNDS",
    "VALID_MARGIN",
    "Calibration",
    "calibrate",
    "inertia_ratios",
    "parse_sigma",
    "parse_targets",
    "rounding_sigma",
]

_COND_LIMIT = 1e12

LIFTOFF_BOUNDS: dict[str, tuple[float, float]] = {"shank_angle0_deg": (-25.0, -5.0)}
"""Default boxes under ``contact=liftoff`` (where :func:`strider_jax.refine.default_bounds`
would be too wide): a release pose with the shank trailing, where lift-off steps are ok
(docs/liftoff.md)."""


def rounding_sigma(value: str | float) -> float:
    """Half a unit in the last digit of ``value`` as written (floats: their shortest repr).

    ``"0.733"`` -> 5e-4, ``"2"`` -> 0.5, ``"1.5e-3"`` -> 5e-5.

    Raises:
        ValueError: not a finite number.
    """
    text = value if isinstance(value, str) else repr(float(value))
    try:
        number = decimal.Decimal(text.strip())
    except decimal.InvalidOperation:
        raise ValueError(f"{text!r} is not a number") from None
    if not number.is_finite():
        raise ValueError(f"{text!r} is not a finite number")
    return 0.5 * 10.0 ** number.as_tuple().exponent


def parse_targets(items: Sequence[str]) -> tuple[dict[str, float], dict[str, float]]:
    """``["step_time=0.733"]`` -> targets ``{"step_time": 0.733}`` and their rounding sigmas.

    Raises:
        ValueError: a malformed item, an unknown metric or a non-numeric value.
    """
    targets, sigma = {}, {}
    for item in items:
        name, text = split_assignment(item, "--target", "METRIC=VALUE")
        if name not in METRIC_NAMES:
            raise ValueError(f"--target {item!r}: unknown metric {name!r}; known metrics: "
                             f"{', '.join(METRIC_NAMES)}")
        value = parse_number(text, f"--target {item!r}: {name}")
        if not math.isfinite(value):
            raise ValueError(f"--target {item!r}: the value must be finite")
        if (why := metric_range_error(name, value)) is not None:
            raise ValueError(f"--target {item!r}: {why}")
        targets[name], sigma[name] = value, rounding_sigma(text)
    return targets, sigma


def parse_sigma(items: Sequence[str]) -> dict[str, float]:
    """``["step_time=0.001"]`` -> ``{"step_time": 0.001}`` (checked by :func:`calibrate`).

    Raises:
        ValueError: a malformed item or a non-numeric value.
    """
    out = {}
    for item in items:
        name, text = split_assignment(item, "--sigma", "METRIC=VALUE")
        out[name] = parse_number(text, f"--sigma {item!r}: {name}")
    return out


@dataclass(frozen=True)
class Calibration:
    """The fit of :func:`calibrate`.

    Attributes:
        fitted: ``{parameter: value}`` of the best ok start.
        targets, sigma: ``{metric: value}`` as given.
        achieved: ``{metric: value}`` of the fitted design.
        residuals: ``achieved - target`` per metric.
        stderr: ``{parameter: standard error}`` (inf where not identifiable).
        covariance: ``(J^T W J)^{-1}``, (P, P) [parameter units^2].
        jacobian: ``dm_k / dtheta_j``, (M, P).
        chi2: ``sum_k r_k^2`` at the fit; ``dof``: M - P.
        failure: label of the fitted design's outcome (``ok`` unless no start was ok).
        at_bound: free parameters at a bound of the box.
        box: the free parameters and bounds.
        run: the optimiser run over every start.
        best: index of the winning start, or None.
        solutions: every ok start's fit ``{"start", "fitted", "chi2", "valid"}``, best
            first (several distinct fits with chi2 ~ 0 mean the targets do not pin the
            parameters down).
        valid: the fitted step is a valid step (every margin > 0).
        margins: ``{margin_*: value}`` of the fitted step [m, s or deg].
        inertia_ratio: ``I_i / (m_i c_i (l_i - c_i))`` per link ``I1..I4`` of the fitted
            design (<= 1 is physically reachable, :func:`inertia_ratios`).
        contact: the contact model of the fit.
        constrained: the constrained fit's report (``require_valid``): ``method``,
            ``success``, ``message``, ``iterations``, ``evaluations``, ``start_valid``,
            ``active_margins`` (those ``<= 5 VALID_MARGIN``), ``runs`` (each SLSQP run's
            ``value``, ``valid``, ``success``, ``message``, ``iterations``); None without one.
        config: the simulation settings of the fit (``Config.to_dict(MODEL_KEYS)``: dt,
            t_max, precision, contact, ...); seed: the Latin hypercube's seed.
    """

    fitted: dict[str, float]
    targets: dict[str, float]
    sigma: dict[str, float]
    achieved: dict[str, float]
    residuals: dict[str, float]
    stderr: dict[str, float]
    covariance: np.ndarray
    jacobian: np.ndarray
    chi2: float
    dof: int
    failure: str
    at_bound: tuple[str, ...]
    box: Box
    run: Run
    best: int | None
    solutions: tuple[dict[str, Any], ...] = ()
    valid: bool = False
    margins: dict[str, float] = dataclasses.field(default_factory=dict)
    inertia_ratio: dict[str, float] = dataclasses.field(default_factory=dict)
    contact: str = "liftoff"
    constrained: dict[str, Any] | None = None
    config: dict[str, Any] = dataclasses.field(default_factory=dict)
    seed: int = 0

    @property
    def within_sigma(self) -> bool:
        """Every residual within its target's uncertainty, ``|m_k - t_k| <= sigma_k``."""
        return self.best is not None and all(
            abs(self.residuals[n]) <= self.sigma[n] for n in self.targets)

    @property
    def inertia_physical(self) -> bool:
        """Every link inertia reachable with its mass, CG and length (ratio in (0, 1])."""
        return bool(self.inertia_ratio) and all(
            0.0 < r <= 1.0 for r in self.inertia_ratio.values())

    @property
    def physical(self) -> bool:
        """``valid and within_sigma and inertia_physical`` (module docstring)."""
        return self.best is not None and self.valid and self.within_sigma \
            and self.inertia_physical

    def to_json(self) -> dict[str, Any]:
        """The JSON summary: fitted, targets, achieved, stderr, failure and diagnostics."""
        return {
            "fitted": self.fitted,
            "targets": self.targets,
            "achieved": self.achieved,
            "stderr": self.stderr,
            "failure": self.failure,
            "residuals": self.residuals,
            "sigma": self.sigma,
            "chi2": self.chi2,
            "dof": self.dof,
            "at_bound": list(self.at_bound),
            "bounds": self.box.bounds(),
            "config": self.config,
            "seed": self.seed,
            "correlation": _correlation(self.covariance).tolist(),
            "starts": len(self.run.value),
            "ok_starts": int(np.sum(np.asarray(self.run.result.failure) == int(Failure.OK))),
            "iterations": int(self.run.iterations[self.best]) if self.best is not None else 0,
            "solutions": list(self.solutions),
            "contact": self.contact,
            "valid": self.valid,
            "margins": self.margins,
            "within_sigma": self.within_sigma,
            "inertia_ratio": self.inertia_ratio,
            "inertia_physical": self.inertia_physical,
            "physical": self.physical,
            "constrained": self.constrained,
        }


def _correlation(cov: np.ndarray) -> np.ndarray:
    d = np.sqrt(np.abs(np.diag(cov)))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov / np.outer(d, d)
    return np.where(np.isfinite(corr), corr, np.nan)


def inertia_ratios(design: Design) -> dict[str, float]:
    """``I_i / (m_i c_i (l_i - c_i))`` per link of a single design, ``{"I1": .., "I4": ..}``.

    ``m c (l - c)`` is the largest inertia about the CG of a mass ``m`` on ``[0, l]`` with
    its CG at ``c`` (all of it at the two ends, ``m (l - c) / l`` at 0 and ``m c / l`` at
    ``l``), so a ratio above 1 is not reachable with that mass, CG and length; inf where
    the bound is 0 (a CG at a joint).
    """
    inertia = np.asarray(design.link_inertias(), dtype=float)
    m, c, length = (np.asarray(x, dtype=float) for x in (design.mass, design.cg, design.length))
    bound = m * c * (length - c)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(bound > 0.0, inertia / np.where(bound > 0.0, bound, 1.0), np.inf)
    return {f"I{i + 1}": float(r) for i, r in enumerate(ratio)}


def _start_points(box: Box, base: Design, n: int, seed: int) -> np.ndarray:
    """Row 0: the base design projected into the box; then a Latin hypercube."""
    from scipy.stats import qmc

    first = np.clip(box.to_unit(box.values(base)), 0.0, 1.0)[None]
    if n == 1:
        return first
    rest = qmc.LatinHypercube(d=box.size, seed=seed).random(n - 1)
    return np.concatenate([first, rest])


def calibrate(targets: Mapping[str, float], free: Sequence[str], base: Design | None = None,
              bounds: Mapping[str, tuple[float, float]] | None = None,
              sigma: Mapping[str, float] | None = None, config: Config | None = None,
              settings: RefineSettings | None = None, starts: int = 8, seed: int = 0,
              log: Callable[[str], None] | None = None,
              require_valid: bool = False) -> Calibration:
    """Fit the ``free`` parameters of ``base`` so that its step metrics match ``targets``.

    Args:
        targets: ``{metric: value}``, e.g. ``{"step_time": 0.733, "stride": 0.539}``.
        free: parameters to fit, e.g. ``("inertia_scale", "shank_angle0_deg")``.
        base: single design holding every other parameter (default: the paper's).
        bounds: ``{name: (lo, hi)}``; defaults from :func:`strider_jax.refine.default_bounds`.
        sigma: ``{metric: uncertainty}``; default :func:`rounding_sigma` of each target.
        config: simulation settings.
        settings: optimiser settings (default L-BFGS, 100 steps, ``gtol`` 1e-9); the
            derivatives are forward mode (``"auto"`` or ``"forward"``): the free
            parameters' tangents through one forward pass give ``F``, the targets and the
            margins with their Jacobian at once, where reverse mode pays a pass a row.
        starts: number of starts: the base design, then a Latin hypercube over the box.
        seed: seed of the Latin hypercube.
        log: progress callback.
        require_valid: if the best fit is not a valid step, go on with a constrained fit
            from it (and, if needed, from the best valid start or end point): SLSQP
            (:func:`scipy.optimize.minimize`) on ``F`` subject to every margin
            ``>= VALID_MARGIN``, with the values and gradients of ``F`` and the margins
            from the same compiled program, at most ``settings.steps`` iterations.

    Returns:
        A :class:`Calibration`.

    Raises:
        ValueError: no targets, an unknown metric or parameter, bad bounds or sigma,
            ``settings.derivatives = "reverse"``.
    """
    if not targets:
        raise ValueError("no targets: give at least one METRIC=VALUE")
    if not (is_integer(starts) and starts >= 1):
        raise ValueError(f"starts = {starts!r} is invalid; allowed: int >= 1")
    targets = {k: float(v) for k, v in targets.items()}
    sigma = {k: float(sigma[k]) if sigma and k in sigma else rounding_sigma(v)
             for k, v in targets.items()}
    extra = sorted(set(sigma) - set(targets))
    if extra:
        raise ValueError(f"sigma given for {', '.join(extra)}, which are not targets")
    config = config or Config()
    dtype = config.dtype
    base = default_design(dtype) if base is None else base.astype(dtype)
    if base.batch_shape:
        raise ValueError("calibrate takes a single base design (no batch axis)")
    validate_design(base)
    objective = Objective.least_squares(targets, sigma)
    bounds = dict(bounds or {})
    if config.contact is Contact.LIFTOFF:
        for name, pair in LIFTOFF_BOUNDS.items():
            if name in free and name not in bounds:
                bounds[name] = pair
    box = make_box(tuple(free), bounds, base)
    settings = settings or RefineSettings(optimizer="lbfgs", steps=100, gtol=1e-9, ftol=1e-12)
    if settings.chunk is None:
        settings = settings.replace(chunk=default_chunk(max(starts, len(targets))))
    if settings.derivatives == "reverse":
        raise ValueError("derivatives = 'reverse' is invalid for a calibration; allowed: "
                         "auto|forward (its rows F, targets and margins share one design: "
                         "one forward pass with the free parameters' tangents gives them all)")
    settings = settings.replace(derivatives="forward")
    config = forward_config(config)
    u0 = _start_points(box, base, starts, seed)
    bases = stack_designs([base] * starts)
    run = minimize(bases, objective, box, u0, config, settings, log)

    ok = np.asarray(run.result.failure) == int(Failure.OK)
    valid = ok & np.asarray(run.result.valid, dtype=bool)
    best = int(np.argmin(np.where(ok, run.value, np.inf))) if np.any(ok) else None
    pick = best if best is not None else 0
    u = run.u[pick]
    names = list(targets)
    evaluate = _Evaluator(base, box, objective, names, config)
    constrained: dict[str, Any] | None = None
    if require_valid and not (best is not None and valid[best]):
        u, constrained = _constrained_fit(evaluate, run, settings.steps, log)
    ev = evaluate(u)
    theta = np.asarray(box.from_unit(u))
    fitted_design = box.apply(base, jnp.asarray(u, dtype))
    jacobian = ev.grad_theta[1:1 + len(names)]
    row = jax.tree.map(lambda x: x[0], ev.result)
    achieved = {n: float(getattr(row, n)) for n in names}
    w = np.array([1.0 / sigma[n] ** 2 for n in names])
    info = jacobian.T @ (w[:, None] * jacobian)
    cov = _inverse(info)
    stderr = np.sqrt(np.where(np.diag(cov) >= 0.0, np.diag(cov), np.inf))
    residuals = {n: achieved[n] - targets[n] for n in names}
    chi2 = float(sum((residuals[n] / sigma[n]) ** 2 for n in names))
    thetas = np.asarray(box.from_unit(run.u))
    solutions = tuple(
        {"start": int(i), "chi2": float(2.0 * run.value[i]), "valid": bool(valid[i]),
         "fitted": {p: float(t) for p, t in zip(box.names, thetas[i], strict=True)}}
        for i in np.flatnonzero(ok)[np.argsort(run.value[ok], kind="stable")]
    )
    margins = {n: float(getattr(row, n)) for n in MARGIN_NAMES}
    failure = Failure(int(row.failure))
    tol = 1e-9
    at_bound = tuple(p for p, uj in zip(box.names, u, strict=True) if uj <= tol or uj >= 1 - tol)
    return Calibration(
        fitted={p: float(t) for p, t in zip(box.names, theta, strict=True)},
        targets=targets, sigma=sigma, achieved=achieved, residuals=residuals,
        stderr={p: float(s) for p, s in zip(box.names, stderr, strict=True)},
        covariance=cov, jacobian=jacobian, chi2=chi2, dof=len(names) - box.size,
        failure=failure.label, at_bound=at_bound, box=box,
        run=run, best=best, solutions=solutions,
        valid=bool(row.valid) and failure is Failure.OK, margins=margins,
        inertia_ratio=inertia_ratios(fitted_design), contact=config.contact.value,
        constrained=constrained, config=config.to_dict(MODEL_KEYS), seed=int(seed),
    )


VALID_MARGIN = 1e-7
"""The least margin [its unit] of a constrained fit (``require_valid``): valid needs > 0."""


@dataclass(frozen=True)
class _Values:
    value: np.ndarray  # (1 + M + len(MARGIN_NAMES),): F, the targets' metrics, the margins
    grad_u: np.ndarray  # (rows, P) d/du
    grad_theta: np.ndarray  # (rows, P) d/dtheta
    result: Any  # StepResult rows


class _Evaluator:
    """``F``, the target metrics and the margins with their derivatives at one point ``u``
    (forward mode: one :func:`~strider_jax.refine.objective.values_and_jacobian` call, the
    free parameters' tangents through one forward pass; the last point is cached)."""

    def __init__(self, base: Design, box: Box, objective: Objective, names: list[str],
                 config: Config) -> None:
        self.base, self.box, self.config = stack_designs([base]), box, config
        self.objective = objective
        self.names = names
        self.calls = 0
        self._key: bytes | None = None
        self._values: _Values | None = None

    def __call__(self, u: Any) -> _Values:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        if self._key != u.tobytes():
            values, jacobian, result = values_and_jacobian(
                self.base, u[None], self.objective, self.box, (*self.names, *MARGIN_NAMES),
                self.config, 1)
            self._values = _Values(values[0], jacobian[0], jacobian[0] / self.box.width(),
                                   result)
            self._key = u.tobytes()
            self.calls += 1
        assert self._values is not None
        return self._values


def _constrained_fit(evaluate: _Evaluator, run: Run, steps: int,
                     log: Callable[[str], None] | None) -> tuple[np.ndarray, dict[str, Any]]:
    """SLSQP on ``F`` with every margin ``>= VALID_MARGIN`` from the best ok point of the run
    (not valid: SLSQP moves it onto the valid region) and, unless that run converged to a
    valid point, from its valid point of lowest ``F`` (starts and end points); the valid end
    point of lowest ``F`` wins."""
    from scipy.optimize import minimize as scipy_minimize

    points = np.concatenate([run.u, run.u0])
    values = np.concatenate([run.value, run.value0])
    failure = np.concatenate([np.asarray(run.result.failure), np.asarray(run.result0.failure)])
    valid = np.concatenate([np.asarray(run.result.valid), np.asarray(run.result0.valid)])
    ok = failure == int(Failure.OK)
    starts = [points[int(np.argmin(np.where(ok, values, np.inf)))]] if np.any(ok) else []
    if np.any(valid & ok):
        starts.append(points[int(np.argmin(np.where(valid & ok, values, np.inf)))])
    if not starts:
        starts = [points[0]]
    m = 1 + len(evaluate.names)
    scale = max(float(evaluate(starts[0]).value[0]), 1.0)
    runs: list[dict[str, Any]] = []
    for start in starts:
        if any(r["valid"] and r["success"] for r in runs):
            break  # the run from the best fit ended at a valid stationary point
        result = scipy_minimize(
            lambda u: evaluate(u).value[0] / scale, start,
            jac=lambda u: evaluate(u).grad_u[0] / scale, method="SLSQP",
            bounds=[(0.0, 1.0)] * start.size,
            constraints=[{"type": "ineq",
                          "fun": lambda u: evaluate(u).value[m:] - VALID_MARGIN,
                          "jac": lambda u: evaluate(u).grad_u[m:]}],
            options={"maxiter": steps, "ftol": 1e-12},
        )
        u = np.clip(result.x, 0.0, 1.0)
        end = evaluate(u)
        is_valid = bool(np.asarray(end.result.valid)[0]) and int(end.result.failure[0]) == 0
        runs.append({"u": u, "value": float(end.value[0]), "valid": is_valid,
                     "success": bool(result.success), "message": str(result.message),
                     "iterations": int(result.nit)})
        if log is not None:
            log(f"constrained fit: {result.message} after {result.nit} iterations, "
                f"F = {end.value[0]:.6g}, valid {is_valid}")
    good = [r for r in runs if r["valid"]]
    if good:
        pick = min(good, key=lambda r: r["value"])
    elif np.any(valid & ok):  # no SLSQP end point is valid: the best valid point found
        pick = {"u": starts[-1], "success": False, "message": "no valid SLSQP end point",
                "iterations": 0}
    else:
        pick = {"u": starts[0], "success": False, "message": "no valid point found",
                "iterations": 0}
    end = evaluate(pick["u"])
    margins = dict(zip(MARGIN_NAMES, end.value[m:].tolist(), strict=True))
    active = [n for n, v in margins.items() if v <= 5.0 * VALID_MARGIN]
    info = {"method": "slsqp", "success": pick["success"], "message": pick["message"],
            "iterations": pick["iterations"], "evaluations": evaluate.calls,
            "start_valid": bool(np.any(valid & ok)), "active_margins": active,
            "runs": [{k: v for k, v in r.items() if k != "u"} for r in runs]}
    return pick["u"], info


def _inverse(info: np.ndarray) -> np.ndarray:
    """``info^{-1}``, or inf on the diagonal where ``info`` is (near) singular."""
    p = info.shape[0]
    if not np.all(np.isfinite(info)):
        return np.full((p, p), np.inf)
    eig = np.linalg.eigvalsh(info)
    if eig[0] <= eig[-1] / _COND_LIMIT or eig[-1] <= 0.0:
        return np.diag(np.full(p, np.inf))
    return np.linalg.inv(info)
