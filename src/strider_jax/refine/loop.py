"""The refinement loop: pure, jitted init/propose/accept steps over one loop pytree of N
starts (projected Adam or L-BFGS with Armijo backtracking, per-start stopping)."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from strider_jax.core.config import Config, is_integer, is_real, plain_numbers
from strider_jax.core.design import Design, validate_design
from strider_jax.core.failure import Failure
from strider_jax.core.params import cg_outside
from strider_jax.physics.metrics import StepResult
from strider_jax.refine.box import Box
from strider_jax.refine.objective import (
    _PARAM_INDEX,
    Objective,
    default_chunk,
    forward_config,
    gradient_config,
    value_and_gradient,
    values_and_jacobian,
)
from strider_jax.refine.stop import Stop

__all__ = ["DERIVATIVES", "FORWARD_MAX_PARAMS", "RefineSettings", "Run", "minimize",
           "minimize_config", "minimize_derivatives"]

DERIVATIVES = ("auto", "forward", "reverse")
""":attr:`RefineSettings.derivatives`."""

FORWARD_MAX_PARAMS = 8
"""``derivatives="auto"`` in :func:`minimize` takes forward mode for boxes of up to this many
free parameters, reverse mode above (its cost does not grow with ``P``). Measured on the
2-core CPU (2026-12-25, 4 starts, compile and run, the same designs to 1e-3 either way):
``P = 4`` lenient 18 s against 35 s (10 steps), lift-off 36 s against 83 s (30 steps);
``P = 8`` lenient 25 s against 39 s (40 steps)."""


@dataclass(frozen=True)
class RefineSettings:
    """Static settings of :func:`minimize`.

    Attributes:
        optimizer: ``"adam"`` or ``"lbfgs"``.
        steps: evaluations per start at most (each is one value and gradient).
        learning_rate: Adam step in normalised coordinates (fraction of the box width).
        memory: L-BFGS memory.
        gtol: stop when the projected-gradient norm (normalised coordinates) is below.
        ftol: an improvement of the best value counts if larger than ``ftol |F_best|``.
        patience: stop after this many steps without such an improvement.
        min_step: stop when the step multiplier ``alpha`` falls below.
        max_step: longest step in normalised coordinates, ``||alpha d||_inf`` (a new
            direction longer than this is shortened to it).
        armijo: L-BFGS sufficient-decrease constant ``c1``.
        chunk: rows per compiled call (:func:`value_and_gradient`); default from the start count.
        derivatives: ``"reverse"`` (:func:`value_and_gradient`: one reverse pass a start,
            whatever the box's size ``P``), ``"forward"``
            (:func:`~strider_jax.refine.objective.values_and_jacobian`: ``P`` tangents through
            one forward pass, cheaper for a few parameters) or ``"auto"``: in
            :func:`minimize` forward up to :data:`FORWARD_MAX_PARAMS` free parameters,
            reverse above (:func:`minimize_derivatives`); forward in a calibration
            (:func:`~strider_jax.analysis.calibrate.calibrate`, whose rows share a design).
    """

    optimizer: str = "lbfgs"
    steps: int = 100
    learning_rate: float = 0.02
    memory: int = 10
    gtol: float = 1e-6
    ftol: float = 1e-7
    patience: int = 15
    min_step: float = 1e-6
    max_step: float = 0.1
    armijo: float = 1e-4
    chunk: int | None = None
    derivatives: str = "auto"

    def __post_init__(self) -> None:
        if self.optimizer not in ("adam", "lbfgs"):
            raise ValueError(f"optimizer = {self.optimizer!r} is invalid; allowed: adam|lbfgs")
        if self.derivatives not in DERIVATIVES:
            raise ValueError(f"derivatives = {self.derivatives!r} is invalid; allowed: "
                             + "|".join(DERIVATIVES))
        for name, low in (("steps", 1), ("memory", 1), ("patience", 1)):
            value = getattr(self, name)
            if not (is_integer(value) and value >= low):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: int >= {low}")
        for name in ("learning_rate", "gtol", "ftol", "min_step", "max_step", "armijo"):
            value = getattr(self, name)
            if not (is_real(value) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: finite >= 0")
        for name in ("learning_rate", "max_step"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid; allowed: > 0")
        if self.chunk is not None and not (is_integer(self.chunk) and self.chunk >= 1):
            raise ValueError(f"chunk = {self.chunk!r} is invalid; allowed: int >= 1")
        plain_numbers(self)

    def replace(self, **changes: Any) -> RefineSettings:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def _optimizer(settings: RefineSettings) -> optax.GradientTransformation:
    if settings.optimizer == "adam":
        return optax.chain(optax.scale_by_adam(), optax.scale(-settings.learning_rate))
    return optax.chain(optax.scale_by_lbfgs(memory_size=settings.memory), optax.scale(-1.0))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class _Loop:
    """Per-start loop state; every field has the leading start axis N."""

    # accepted iterate
    u: jax.Array  # (N, P) normalised parameters
    value: jax.Array  # (N,) F(u)
    grad: jax.Array  # (N, P) dF/du
    # optimiser
    opt_state: Any
    direction: jax.Array  # (N, P) current search direction
    fresh: jax.Array  # (N,) bool: the next proposal computes a new direction
    alpha: jax.Array  # (N,) step multiplier
    # best feasible point and stopping
    best_u: jax.Array  # (N, P)
    best_value: jax.Array  # (N,)
    since_best: jax.Array  # (N,) int32 steps without a significant improvement
    iterations: jax.Array  # (N,) int32 evaluations after the start
    stop: jax.Array  # (N,) int32 Stop code
    pg_norm: jax.Array  # (N,) projected-gradient norm at u


def _where(mask: jax.Array, a: Any, b: Any) -> Any:
    def pick(x: jax.Array, y: jax.Array) -> jax.Array:
        m = jnp.reshape(mask, mask.shape + (1,) * (jnp.ndim(x) - mask.ndim))
        return jnp.where(m, x, y)

    return jax.tree.map(pick, a, b)


def _pg_norm(u: jax.Array, g: jax.Array) -> jax.Array:
    return jnp.max(jnp.abs(u - jnp.clip(u - g, 0.0, 1.0)), axis=-1)


def _reduced(u: jax.Array, g: jax.Array) -> jax.Array:
    blocked = ((u <= 0.0) & (g > 0.0)) | ((u >= 1.0) & (g < 0.0))
    return jnp.where(blocked, 0.0, g)


@partial(jax.jit, static_argnames="settings")
def _init(u: jax.Array, value: jax.Array, grad: jax.Array, feasible: jax.Array,
          settings: RefineSettings) -> _Loop:
    opt = _optimizer(settings)
    n = u.shape[0]
    pg = _pg_norm(u, grad)
    stop = jnp.select([~feasible, pg <= settings.gtol],
                      [int(Stop.FAILED_START), int(Stop.CONVERGED)], int(Stop.RUNNING))
    zero = jnp.zeros(n, jnp.int32)
    return _Loop(
        u=u, value=value, grad=grad, opt_state=jax.vmap(opt.init)(u),
        direction=jnp.zeros_like(u), fresh=jnp.ones(n, bool), alpha=jnp.ones_like(value),
        best_u=u, best_value=jnp.where(feasible, value, jnp.inf), since_best=zero,
        iterations=zero, stop=stop.astype(jnp.int32), pg_norm=pg,
    )


@partial(jax.jit, static_argnames="settings")
def _propose(loop: _Loop, settings: RefineSettings) -> tuple[_Loop, jax.Array]:
    opt = _optimizer(settings)
    g = _reduced(loop.u, loop.grad)
    update, state = jax.vmap(opt.update)(g, loop.opt_state, loop.u)
    if settings.optimizer == "lbfgs":
        slope = jnp.sum(g * update, axis=-1)
        bad = ~(slope < 0.0) | ~jnp.all(jnp.isfinite(update), axis=-1)
        g_norm = jnp.linalg.norm(g, axis=-1, keepdims=True)
        steepest = -0.1 * g / jnp.where(g_norm > 0.0, g_norm, 1.0)
        update = jnp.where(bad[:, None], steepest, update)
        state = _where(bad, jax.vmap(opt.init)(loop.u), state)
    length = jnp.max(jnp.abs(update), axis=-1, keepdims=True)
    update = update * jnp.minimum(1.0, settings.max_step / jnp.where(length > 0.0, length, 1.0))
    direction = jnp.where(loop.fresh[:, None], update, loop.direction)
    opt_state = _where(loop.fresh, state, loop.opt_state)
    trial = jnp.clip(loop.u + loop.alpha[:, None] * direction, 0.0, 1.0)
    running = loop.stop == int(Stop.RUNNING)
    trial = jnp.where(running[:, None], trial, loop.u)
    loop = dataclasses.replace(loop, direction=direction, opt_state=opt_state,
                               fresh=jnp.zeros_like(loop.fresh))
    return loop, trial


@partial(jax.jit, static_argnames="settings")
def _accept(loop: _Loop, trial: jax.Array, value: jax.Array, grad: jax.Array,
            feasible: jax.Array, settings: RefineSettings) -> tuple[_Loop, jax.Array]:
    opt = _optimizer(settings)
    running = loop.stop == int(Stop.RUNNING)
    step = trial - loop.u
    ok = running & feasible & jnp.isfinite(value) & jnp.all(jnp.isfinite(grad), axis=-1)
    if settings.optimizer == "lbfgs":
        decrease = value <= loop.value + settings.armijo * jnp.sum(loop.grad * step, axis=-1)
        accept = ok & decrease
        sy = jnp.sum(step * (grad - loop.grad), axis=-1)
        scale = jnp.linalg.norm(step, axis=-1) * jnp.linalg.norm(grad - loop.grad, axis=-1)
        curved = sy > 1e-10 * scale
        reset = accept & ~curved
        opt_state = _where(reset, jax.vmap(opt.init)(trial), loop.opt_state)
        alpha = jnp.where(accept, jnp.minimum(1.0, 2.0 * loop.alpha), 0.5 * loop.alpha)
    else:
        accept = ok
        opt_state = loop.opt_state
        alpha = jnp.where(accept, jnp.minimum(1.0, 1.25 * loop.alpha), 0.5 * loop.alpha)
    # the optimiser state already holds the accepted point (see _propose): a rejected
    # trial changes only alpha, and the next proposal retries the same direction
    u = jnp.where(accept[:, None], trial, loop.u)
    new_value = jnp.where(accept, value, loop.value)
    new_grad = jnp.where(accept[:, None], grad, loop.grad)
    better = accept & (value < loop.best_value)
    significant = accept & (value < loop.best_value - settings.ftol * jnp.abs(loop.best_value))
    iterations = loop.iterations + running
    since_best = jnp.where(significant, 0, loop.since_best + running)
    pg = _pg_norm(u, new_grad)
    stop = jnp.select(
        [~running, accept & (pg <= settings.gtol), iterations >= settings.steps,
         since_best >= settings.patience, alpha < settings.min_step],
        [loop.stop, int(Stop.CONVERGED), int(Stop.MAX_STEPS), int(Stop.STALLED),
         int(Stop.NO_PROGRESS)],
        int(Stop.RUNNING),
    ).astype(jnp.int32)
    new = _Loop(
        u=u, value=new_value, grad=new_grad, opt_state=opt_state, direction=loop.direction,
        fresh=accept, alpha=jnp.where(running, alpha, loop.alpha),
        best_u=jnp.where(better[:, None], trial, loop.best_u),
        best_value=jnp.where(better, value, loop.best_value), since_best=since_best,
        iterations=iterations, stop=stop, pg_norm=jnp.where(running, pg, loop.pg_norm),
    )
    return new, accept


@dataclass(frozen=True)
class Run:
    """Host-side outcome of :func:`minimize` for N starts.

    Attributes:
        box: the free parameters and their bounds.
        u0: start points, (N, P) normalised; ``u`` best feasible points (N, P).
        value0: ``F`` at the starts, (N,); ``value``: at ``u`` (N,).
        result0: step results at the starts; ``result``: at ``u``.
        iterations: evaluations per start after the first, (N,).
        pg_norm: projected-gradient norm at the last accepted point, (N,).
        stop: :class:`Stop` codes, (N,).
        history: per step ``{value, best_value, pg_norm, alpha, accepted, trial_value,
            failure, valid}`` arrays (T + 1, N) (``trial_*``, ``failure`` and ``valid``: the
            point evaluated at that step, ``value``: the accepted one); row 0 is the start.
        wall_s: wall time of the loop including compilation [s].
    """

    box: Box
    u0: np.ndarray
    u: np.ndarray
    value0: np.ndarray
    value: np.ndarray
    result0: StepResult
    result: StepResult
    iterations: np.ndarray
    pg_norm: np.ndarray
    stop: np.ndarray
    history: dict[str, np.ndarray]
    wall_s: float


def _feasible(value: np.ndarray, grad_u: np.ndarray, result: StepResult, design: Design,
              keep_valid: np.ndarray | None = None) -> np.ndarray:
    """An ok step with a finite value and gradient and every CG on its link; where
    ``keep_valid``, also a valid step (a start that makes one never trades it for a lower
    cost: the cost has no term for the margins without a failure code of their own)."""
    cg_inside = ~np.any(cg_outside(design.cg, design.length), axis=-1)
    ok = ((np.asarray(result.failure) == int(Failure.OK)) & np.isfinite(value)
          & np.all(np.isfinite(grad_u), axis=-1) & cg_inside)
    return ok if keep_valid is None else ok & (~keep_valid | np.asarray(result.valid, bool))


def _evaluate(base: Design, points: jax.Array, design: Design, objective: Objective,
              box: Box, config: Config, chunk: int, forward: bool,
              ) -> tuple[np.ndarray, np.ndarray, StepResult]:
    """``F``, ``dF/du`` (N, P) and the step results at ``points`` (``design``: ``base``
    with the box's parameters set from them)."""
    if forward:
        values, jacobian, result = values_and_jacobian(base, points, objective, box,
                                                       config=config, chunk=chunk)
        return values[:, 0], jacobian[:, 0], result
    ev = value_and_gradient(design, objective, config, chunk)
    grad_u = ev.gradient[:, [_PARAM_INDEX[n] for n in box.names]] * box.width()
    return ev.value, grad_u, ev.result


def minimize_derivatives(settings: RefineSettings, box: Box) -> str:
    """The derivatives :func:`minimize` takes, ``"forward"`` or ``"reverse"``: the settings',
    or for ``"auto"`` forward up to :data:`FORWARD_MAX_PARAMS` free parameters."""
    if settings.derivatives != "auto":
        return settings.derivatives
    return "forward" if box.size <= FORWARD_MAX_PARAMS else "reverse"


def minimize_config(config: Config | None, settings: RefineSettings, box: Box) -> Config:
    """The settings :func:`minimize` simulates with: ``config`` made forward-differentiable
    (:func:`~strider_jax.refine.objective.forward_config`) or reverse-differentiable
    (:func:`gradient_config`), as :func:`minimize_derivatives` says."""
    if minimize_derivatives(settings, box) == "forward":
        return forward_config(config)
    return gradient_config(config)


def minimize(base: Design, objective: Objective, box: Box, u0: Any,
             config: Config | None = None, settings: RefineSettings | None = None,
             log: Callable[[str], None] | None = None, log_every: int = 10,
             keep_valid: bool = False) -> Run:
    """Minimise ``F`` over the box from N starts at once (:mod:`strider_jax.refine`).

    Args:
        base: the N start designs (N,); parameters outside ``box`` stay as they are.
        objective: what to minimise, one :class:`Objective` for every start.
        box: the free parameters and bounds.
        u0: start points in normalised coordinates, (N, P); clipped to [0, 1].
        config: simulation settings (made differentiable by :func:`gradient_config` for
            reverse mode, or by :func:`~strider_jax.refine.objective.forward_config` for
            forward mode: :func:`minimize_derivatives`).
        settings: optimiser settings.
        log: called with a one-line progress report every ``log_every`` steps.
        log_every: steps between reports.
        keep_valid: from a start that makes a valid step, accept only valid trials (the
            cost refinement: its objective cannot see the margins without a failure code).

    Returns:
        A :class:`Run`. A start that is not an ok design stops at once (``failed_start``).
    """
    t0 = time.perf_counter()
    settings = settings or RefineSettings()
    forward = minimize_derivatives(settings, box) == "forward"
    config = minimize_config(config, settings, box)
    validate_design(base)
    if len(base.batch_shape) != 1:
        raise ValueError(f"base must have one batch axis (N,), got {base.batch_shape}")
    n = base.batch_shape[0]
    dtype = config.dtype
    u = jnp.clip(jnp.asarray(u0, dtype), 0.0, 1.0)
    if u.shape != (n, box.size):
        raise ValueError(f"u0 must have shape {(n, box.size)}, got {u.shape}")
    chunk = settings.chunk or default_chunk(n)
    base = base.astype(dtype)
    apply = jax.jit(box.apply)

    def run_eval(points: jax.Array, keep_valid: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, StepResult, np.ndarray, jax.Array]:
        design = apply(base, points)
        value, grad_u, result = _evaluate(base, points, design, objective, box, config,
                                          chunk, forward)
        feasible = _feasible(value, grad_u, result, design, keep_valid)
        return value, result, feasible, jnp.asarray(grad_u, dtype)

    value0, result0, feasible0, grad0 = run_eval(u)
    valid0 = np.asarray(result0.valid, bool) if keep_valid else None
    loop = _init(u, jnp.asarray(value0, dtype), grad0, jnp.asarray(feasible0), settings)
    keys = ("value", "best_value", "pg_norm", "alpha", "accepted", "trial_value", "failure",
            "valid")
    history: dict[str, list[np.ndarray]] = {k: [] for k in keys}

    def record(lp: _Loop, accepted: Any, value: np.ndarray, result: StepResult) -> None:
        h = jax.device_get({"value": lp.value, "best_value": lp.best_value,
                            "pg_norm": lp.pg_norm, "alpha": lp.alpha})
        for key, val in h.items():
            history[key].append(np.asarray(val))
        history["accepted"].append(np.asarray(accepted))
        history["trial_value"].append(np.asarray(value))
        history["failure"].append(np.asarray(result.failure))
        history["valid"].append(np.asarray(result.valid, bool))

    record(loop, feasible0, value0, result0)
    for it in range(1, settings.steps + 1):
        if not np.any(np.asarray(loop.stop) == int(Stop.RUNNING)):
            break
        loop, trial = _propose(loop, settings)
        value, result, feasible, grad = run_eval(trial, valid0)
        loop, accepted = _accept(loop, trial, jnp.asarray(value, dtype), grad,
                                 jnp.asarray(feasible), settings)
        record(loop, accepted, value, result)
        if log is not None and (it % log_every == 0 or it == 1):
            best = np.asarray(loop.best_value)
            running = int(np.sum(np.asarray(loop.stop) == int(Stop.RUNNING)))
            finite = best[np.isfinite(best)]
            best_txt = f"{finite.min():.6g}" if finite.size else "none"
            log(f"step {it:4d}: best F {best_txt}, running {running}/{n}, "
                f"accepted {int(np.sum(np.asarray(accepted)))}, {time.perf_counter() - t0:.1f} s")

    stop = np.asarray(loop.stop).copy()
    stop[stop == int(Stop.RUNNING)] = int(Stop.MAX_STEPS)
    best_u = np.asarray(loop.best_u)
    value, result, _, _ = run_eval(jnp.asarray(best_u, dtype))
    return Run(
        box=box, u0=np.asarray(u), u=best_u, value0=value0, value=value,
        result0=result0, result=result,
        iterations=np.asarray(loop.iterations), pg_norm=np.asarray(loop.pg_norm), stop=stop,
        history={k: np.stack(v) for k, v in history.items()},
        wall_s=time.perf_counter() - t0,
    )

