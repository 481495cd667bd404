"""Gradient refinement: many box-constrained starts at once, in one vmapped optax loop.

**Objective.** Every optimisation here minimises, per design, the scalar

$$F(\\theta) = a\\,J(\\theta) + \\sum_k b_k\\,m_k(\\theta) + \\sum_k c_k\\,(m_k(\\theta) - t_k)^2,$$

with ``J`` the Table 1 cost (:mod:`strider_jax.cost`, or the failure penalty), ``m_k`` the
step metrics in :data:`~strider_jax.metrics.METRIC_NAMES` order and ``(a, b, c, t)`` an
:class:`Objective`. Refinement uses ``a = 1``; calibration ``c_k = 1 / (2 sigma_k^2)``
(weighted least squares); a Jacobian row ``b = e_k``. The weights are traced, so one
compiled reverse-mode program (:func:`evaluate`: ``jax.value_and_grad`` of
:func:`~strider_jax.simulate.simulate_step` under ``vmap``, ``Config(early_exit=False)``,
each block of RK4 steps ``jax.checkpoint``-ed) serves all of them; it compiles once per
``(Config, chunk)``.

**Box.** The free parameters ``theta_j in [lo_j, hi_j]`` (:class:`Box`) are optimised in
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
"""

from __future__ import annotations

import dataclasses
import enum
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from strider_jax.config import Config
from strider_jax.design import PARAM_NAMES, PARAMS, Design, validate_design
from strider_jax.failure import Failure
from strider_jax.metrics import METRIC_NAMES, StepResult
from strider_jax.simulate import simulate_step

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
    "evaluate",
    "gradient_config",
    "make_box",
    "minimize",
    "parse_bounds",
    "parse_names",
    "refine",
    "refinement_table",
]

COST_TERMS: tuple[str, ...] = ("cost", "cost_ratio", "cost_velocity", "cost_cg", "cost_stride")
"""The cost and its four weighted terms, as metric names."""

PAPER_BOUNDS: dict[str, tuple[float, float]] = {
    "l3": (0.5, 1.5),
    "l4": (0.5, 1.5),
    "c4": (0.0, 0.75),
}
"""The ranges of the paper's grid optimisation (section "Parametric Study") [m]."""

_ABSOLUTE_BOUNDS: dict[str, tuple[float, float]] = {
    "inertia_scale": (0.1, 10.0),
    "phi0": (-0.5, 0.5),
    "shank_angle0_deg": (-30.0, 30.0),
    "b_knee": (0.0, 1.0),
}
_NOT_FREE = ("w1", "w2", "w3", "w4")
_K = len(METRIC_NAMES)
_METRIC_INDEX = {name: i for i, name in enumerate(METRIC_NAMES)}
_PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}
_MAX_CHUNK = 1024


class Stop(enum.IntEnum):
    """Why a start stopped (``RUNNING`` while it has not)."""

    RUNNING = -1
    CONVERGED = 0
    STALLED = 1
    NO_PROGRESS = 2
    MAX_STEPS = 3
    FAILED_START = 4

    @property
    def label(self) -> str:
        """Lower-case name used in tables and JSON."""
        return self.name.lower()

    @property
    def message(self) -> str:
        """A readable explanation."""
        return _STOP_MESSAGES[self]


_STOP_MESSAGES = {
    Stop.RUNNING: "still running",
    Stop.CONVERGED: "projected-gradient norm below gtol",
    Stop.STALLED: "no relative improvement of the best value above ftol for `patience` steps",
    Stop.NO_PROGRESS: "the step multiplier fell below min_step (every trial rejected)",
    Stop.MAX_STEPS: "the step budget was used up",
    Stop.FAILED_START: "the start itself is not an ok design; nothing to refine",
}


# --------------------------------------------------------------------------- objective


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Objective:
    """Weights of ``F = a J + sum_k b_k m_k + sum_k c_k (m_k - t_k)^2`` (module docstring).

    Attributes:
        cost_weight: ``a``, () [-].
        linear: ``b``, (K,) in METRIC_NAMES order [1/unit of m_k].
        quadratic: ``c``, (K,) [1/unit of m_k^2].
        target: ``t``, (K,) [unit of m_k].
    """

    cost_weight: jax.Array
    linear: jax.Array
    quadratic: jax.Array
    target: jax.Array

    @staticmethod
    def cost(dtype: Any = None) -> Objective:
        """``F = J``: the Table 1 cost."""
        z = np.zeros(_K)
        return Objective(*(jnp.asarray(x, dtype) for x in (1.0, z, z, z)))

    @staticmethod
    def metric(name: str, dtype: Any = None) -> Objective:
        """``F = m_name`` (a Jacobian row)."""
        lin = np.zeros(_K)
        lin[_metric_index(name)] = 1.0
        z = np.zeros(_K)
        return Objective(*(jnp.asarray(x, dtype) for x in (0.0, lin, z, z)))

    @staticmethod
    def least_squares(targets: Mapping[str, float], sigma: Mapping[str, float],
                      dtype: Any = None) -> Objective:
        """``F = sum_k ((m_k - t_k) / sigma_k)^2 / 2`` over the named targets."""
        quad, target = np.zeros(_K), np.zeros(_K)
        for name, value in targets.items():
            i = _metric_index(name)
            s = float(sigma[name])
            if not (math.isfinite(s) and s > 0.0):
                raise ValueError(f"sigma of target {name} = {s!r} is invalid; allowed (0, inf)")
            if not math.isfinite(float(value)):
                raise ValueError(f"target {name} = {value!r} is not finite")
            quad[i], target[i] = 0.5 / s**2, float(value)
        z = np.zeros(())
        return Objective(*(jnp.asarray(x, dtype) for x in (z, np.zeros(_K), quad, target)))

    def astype(self, dtype: Any) -> Objective:
        """Cast every field to ``dtype``."""
        return jax.tree.map(lambda x: jnp.asarray(x, dtype), self)


def _metric_index(name: str) -> int:
    try:
        return _METRIC_INDEX[name]
    except KeyError:
        raise ValueError(f"unknown metric {name!r}; known metrics: {', '.join(METRIC_NAMES)}") \
            from None


def _objective_value(design: Design, objective: Objective,
                     config: Config) -> tuple[jax.Array, StepResult]:
    result = simulate_step(design, config).result
    metrics = jnp.stack([getattr(result, name) for name in METRIC_NAMES])
    # mask the metrics first (double where): an unused, non-finite metric of a failed
    # step must not turn 0 * m into NaN, in the value or in the gradient.
    lin = jnp.where(objective.linear != 0.0, metrics, 0.0)
    dev = jnp.where(objective.quadratic != 0.0, metrics - objective.target, 0.0)
    cost = jnp.where(objective.cost_weight != 0.0, result.cost, 0.0)
    value = objective.cost_weight * cost + objective.linear @ lin + objective.quadratic @ dev**2
    return value, result


@partial(jax.jit, static_argnames="config")
def _value_and_grad(design: Design, objective: Objective,
                    config: Config) -> tuple[jax.Array, jax.Array, StepResult]:
    def one(d: Design, o: Objective) -> tuple[jax.Array, jax.Array, StepResult]:
        fn = jax.value_and_grad(_objective_value, has_aux=True, allow_int=True)
        (value, result), g = fn(d, o, config)
        return value, jnp.stack([g.get(name) for name in PARAM_NAMES]), result

    return jax.vmap(one)(design, objective)


@dataclass(frozen=True)
class Evaluation:
    """Host-side values of :func:`evaluate` for N designs.

    Attributes:
        value: ``F``, (N,).
        gradient: ``dF/dp`` for every flat parameter in PARAM_NAMES order, (N, len(PARAM_NAMES));
            the ``I_i`` column is the derivative with respect to the given inertia (zero
            where link ``i`` uses the rod formula: use ``inertia_scale`` there).
        result: the step results, fields (N,).
    """

    value: np.ndarray
    gradient: np.ndarray
    result: StepResult

    def grad(self, name: str) -> np.ndarray:
        """The gradient column of flat parameter ``name``, (N,)."""
        return self.gradient[:, _PARAM_INDEX[name]]


def gradient_config(config: Config | None = None) -> Config:
    """``config`` made reverse-mode differentiable: ``early_exit=False``, no trajectory."""
    config = config or Config()
    return config.replace(early_exit=False, save_trajectory=False)


def default_chunk(n: int) -> int:
    """Rows per compiled call: the power of two >= ``n``, at most 1024."""
    return min(_MAX_CHUNK, 1 << max(0, math.ceil(math.log2(max(n, 1)))))


def _rows(tree: Any, idx: np.ndarray) -> Any:
    return jax.tree.map(lambda x: x[idx], tree)


def _broadcast(tree: Any, n: int) -> Any:
    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), tree)


def evaluate(design: Design, objective: Objective, config: Config | None = None,
             chunk: int | None = None) -> Evaluation:
    """``F``, ``dF/dp`` and the step results of N designs, by reverse mode.

    Args:
        design: batched designs, fields (N, ...).
        objective: one :class:`Objective` (broadcast) or one per design (N,).
        config: settings; made differentiable by :func:`gradient_config`.
        chunk: rows per compiled call (the last chunk is padded by repeating its last
            row); default :func:`default_chunk` of N. Equal chunks share one program.

    Returns:
        An :class:`Evaluation`.
    """
    config = gradient_config(config)
    config.check_runtime()
    if len(design.batch_shape) != 1:
        raise ValueError(f"design must have one batch axis (N,), got {design.batch_shape}")
    n = design.batch_shape[0]
    chunk = default_chunk(n) if chunk is None else chunk
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f"chunk = {chunk!r} is invalid; allowed: int >= 1")
    design = design.astype(config.dtype)
    objective = objective.astype(config.dtype)
    if objective.linear.ndim == 1:
        objective = _broadcast(objective, n)
    n_pad = -(-n // chunk) * chunk
    idx = np.minimum(np.arange(n_pad), n - 1)
    values, grads, results = [], [], []
    for start in range(0, n_pad, chunk):
        rows = idx[start:start + chunk]
        v, g, r = _value_and_grad(_rows(design, rows), _rows(objective, rows), config)
        values.append(v)
        grads.append(g)
        results.append(r)
    value, grad, result = jax.device_get((values, grads, results))
    result = jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *result)
    return Evaluation(np.concatenate(value)[:n], np.concatenate(grad)[:n], result)


# --------------------------------------------------------------------------- box


@dataclass(frozen=True)
class Box:
    """Free parameters and their bounds (static, hashable).

    Attributes:
        names: flat parameter names, (P,).
        low: lower bounds, (P,) [unit of each parameter].
        high: upper bounds, (P,).
    """

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "low", tuple(float(x) for x in self.low))
        object.__setattr__(self, "high", tuple(float(x) for x in self.high))
        if not self.names:
            raise ValueError("no free parameters: name at least one")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"free parameters repeat a name: {', '.join(self.names)}")
        if not len(self.low) == len(self.high) == len(self.names):
            raise ValueError("Box needs one low and one high bound per name")
        for name, lo, hi in zip(self.names, self.low, self.high, strict=True):
            _check_bound(name, lo, hi)

    @property
    def size(self) -> int:
        """Number of free parameters P."""
        return len(self.names)

    def width(self) -> np.ndarray:
        """``hi - lo``, (P,)."""
        return np.asarray(self.high) - np.asarray(self.low)

    def to_unit(self, theta: Any) -> np.ndarray:
        """``u = (theta - lo) / (hi - lo)``, (..., P), not clipped."""
        return (np.asarray(theta, float) - np.asarray(self.low)) / self.width()

    def from_unit(self, u: Any) -> Any:
        """``theta = lo + u (hi - lo)``, (..., P)."""
        low = jnp.asarray(self.low, jnp.result_type(u))
        width = jnp.asarray(self.width(), jnp.result_type(u))
        return low + u * width

    def values(self, design: Design) -> np.ndarray:
        """The free parameters of a design, (..., P)."""
        return np.stack([np.asarray(design.get(n), float) for n in self.names], axis=-1)

    def apply(self, design: Design, u: Any) -> Design:
        """``design`` with the free parameters set from ``u`` (..., P)."""
        theta = self.from_unit(u)
        for j, name in enumerate(self.names):
            design = design.set(name, theta[..., j])
        return design


def _check_bound(name: str, lo: float, hi: float) -> None:
    if name not in PARAMS:
        raise ValueError(f"unknown design parameter {name!r}; known: {', '.join(PARAM_NAMES)}")
    if name in _NOT_FREE:
        raise ValueError(f"{name} is a cost weight: it defines the objective and cannot be free")
    spec = PARAMS[name]
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"bounds of {name} = {lo!r}:{hi!r} are invalid: need finite LO < HI")
    low_ok = lo > spec.low if spec.low_open else lo >= spec.low
    if not low_ok or hi > spec.high:
        op = "(" if spec.low_open else "["
        raise ValueError(
            f"bounds of {name} = {lo:g}:{hi:g} leave its allowed range "
            f"{op}{spec.low:g}, {spec.high:g}] {spec.unit}"
        )


def parse_names(text: str | Sequence[str]) -> tuple[str, ...]:
    """``"l3,l4,c4,k"`` -> ``("l3", "l4", "c4", "k")`` (checked against PARAM_NAMES)."""
    items = text.split(",") if isinstance(text, str) else list(text)
    names = tuple(n.strip() for n in items if n.strip())
    for name in names:
        if name not in PARAMS:
            raise ValueError(f"unknown design parameter {name!r}; known: {', '.join(PARAM_NAMES)}")
    if not names:
        raise ValueError("no free parameters: name at least one")
    return names


def parse_bounds(items: Sequence[str]) -> dict[str, tuple[float, float]]:
    """``["l3=0.4:0.8"]`` -> ``{"l3": (0.4, 0.8)}``.

    Raises:
        ValueError: a malformed item, an unknown name or a non-numeric bound.
    """
    out: dict[str, tuple[float, float]] = {}
    for item in items:
        name, sep, rest = item.partition("=")
        lo_text, colon, hi_text = rest.partition(":")
        name = name.strip()
        if not sep or not colon or not name:
            raise ValueError(f"--bounds {item!r}: expected NAME=LO:HI")
        if name not in PARAMS:
            raise ValueError(f"--bounds {item!r}: unknown design parameter {name!r}")
        try:
            out[name] = (float(lo_text), float(hi_text))
        except ValueError:
            raise ValueError(f"--bounds {item!r}: LO and HI must be numbers") from None
    return out


def default_bounds(name: str, base: Design) -> tuple[float, float]:
    """The default box of one parameter around a single base design.

    ``l3``, ``l4``, ``c4``: the paper's optimisation ranges (:data:`PAPER_BOUNDS`).
    ``I_i``: ``[0.01 b, b]`` with the physical bound ``b = m_i c_i (l_i - c_i)`` (the
    largest inertia about the CG of a mass on ``[0, l_i]`` with its CG at ``c_i``).
    ``inertia_scale`` [0.1, 10], ``phi0`` +-0.5 rad, ``shank_angle0_deg`` +-30 deg,
    ``b_knee`` [0, 1] N m s/rad. Anything else: +-50 % of the base value.
    """
    if name in PAPER_BOUNDS:
        return PAPER_BOUNDS[name]
    if name in _ABSOLUTE_BOUNDS:
        return _ABSOLUTE_BOUNDS[name]
    spec = PARAMS.get(name)
    if spec is None:
        raise ValueError(f"unknown design parameter {name!r}; known: {', '.join(PARAM_NAMES)}")
    if spec.field == "inertia":
        i = spec.index
        m, c, length = (float(np.asarray(x)[i]) for x in (base.mass, base.cg, base.length))
        bound = m * c * (length - c)
        if not bound > 0.0:
            raise ValueError(f"no default bounds for {name}: m{i + 1} c{i + 1} (l{i + 1} - "
                             f"c{i + 1}) = {bound:g} kg m^2; give --bounds {name}=LO:HI")
        return 0.01 * bound, bound
    value = float(np.asarray(base.get(name)))
    if not math.isfinite(value) or value == 0.0:
        raise ValueError(f"no default bounds for {name} = {value:g}; give --bounds {name}=LO:HI")
    lo, hi = sorted((0.5 * value, 1.5 * value))
    return max(lo, spec.low) if not spec.low_open else lo, min(hi, spec.high)


def make_box(names: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None = None,
             base: Design | None = None) -> Box:
    """A :class:`Box` of ``names``: ``bounds`` where given, else :func:`default_bounds`.

    Args:
        names: free parameters.
        bounds: ``{name: (lo, hi)}`` overrides; a name not free is an error.
        base: single design the relative defaults refer to (default: the paper's).

    Raises:
        ValueError: an unknown or repeated name, bounds for a parameter that is not free,
            ``lo >= hi``, or bounds outside the parameter's allowed range.
    """
    from strider_jax.design import default_design

    names = tuple(names)
    bounds = dict(bounds or {})
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise ValueError(f"--bounds given for {', '.join(extra)}, which are not free "
                         f"(free: {', '.join(names)})")
    base = default_design() if base is None else base
    if base.batch_shape:
        base = jax.tree.map(lambda x: x[0], base)
    pairs = [bounds[n] if n in bounds else default_bounds(n, base) for n in names]
    return Box(names, tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))


# --------------------------------------------------------------------------- the loop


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
        chunk: rows per compiled call (:func:`evaluate`); default from the start count.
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

    def __post_init__(self) -> None:
        if self.optimizer not in ("adam", "lbfgs"):
            raise ValueError(f"optimizer = {self.optimizer!r} is invalid; allowed: adam|lbfgs")
        for name, low in (("steps", 1), ("memory", 1), ("patience", 1)):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= low):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: int >= {low}")
        for name in ("learning_rate", "gtol", "ftol", "min_step", "max_step", "armijo"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: finite >= 0")
        for name in ("learning_rate", "max_step"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid; allowed: > 0")
        if self.chunk is not None and not (isinstance(self.chunk, int) and self.chunk >= 1):
            raise ValueError(f"chunk = {self.chunk!r} is invalid; allowed: int >= 1")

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


@jax.jit
def _cg_inside(design: Design) -> jax.Array:
    return jnp.all(design.cg <= design.length, axis=-1)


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
            failure}`` arrays (T + 1, N) (``trial_*``: the point evaluated at that step,
            ``value``: the accepted one); row 0 is the start.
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


def _feasible(ev: Evaluation, design: Design, box: Box) -> np.ndarray:
    grad_u = ev.gradient[:, [_PARAM_INDEX[n] for n in box.names]]
    return ((np.asarray(ev.result.failure) == int(Failure.OK)) & np.isfinite(ev.value)
            & np.all(np.isfinite(grad_u), axis=-1) & np.asarray(_cg_inside(design)))


def _grad_u(ev: Evaluation, box: Box) -> np.ndarray:
    return ev.gradient[:, [_PARAM_INDEX[n] for n in box.names]] * box.width()


def minimize(base: Design, objective: Objective, box: Box, u0: Any,
             config: Config | None = None, settings: RefineSettings | None = None,
             log: Callable[[str], None] | None = None, log_every: int = 10) -> Run:
    """Minimise ``F`` over the box from N starts at once (module docstring).

    Args:
        base: the N start designs (N,); parameters outside ``box`` stay as they are.
        objective: what to minimise, one :class:`Objective` for every start.
        box: the free parameters and bounds.
        u0: start points in normalised coordinates, (N, P); clipped to [0, 1].
        config: simulation settings (made differentiable by :func:`gradient_config`).
        settings: optimiser settings.
        log: called with a one-line progress report every ``log_every`` steps.
        log_every: steps between reports.

    Returns:
        A :class:`Run`. A start that is not an ok design stops at once (``failed_start``).
    """
    t0 = time.perf_counter()
    config = gradient_config(config)
    settings = settings or RefineSettings()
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

    def run_eval(points: jax.Array) -> tuple[Evaluation, np.ndarray, jax.Array]:
        design = apply(base, points)
        ev = evaluate(design, objective, config, chunk)
        feasible = _feasible(ev, design, box)
        return ev, feasible, jnp.asarray(_grad_u(ev, box), dtype)

    ev0, feasible0, grad0 = run_eval(u)
    loop = _init(u, jnp.asarray(ev0.value, dtype), grad0, jnp.asarray(feasible0), settings)
    keys = ("value", "best_value", "pg_norm", "alpha", "accepted", "trial_value", "failure")
    history: dict[str, list[np.ndarray]] = {k: [] for k in keys}

    def record(lp: _Loop, accepted: Any, ev: Evaluation) -> None:
        h = jax.device_get({"value": lp.value, "best_value": lp.best_value,
                            "pg_norm": lp.pg_norm, "alpha": lp.alpha})
        for key, val in h.items():
            history[key].append(np.asarray(val))
        history["accepted"].append(np.asarray(accepted))
        history["trial_value"].append(np.asarray(ev.value))
        history["failure"].append(np.asarray(ev.result.failure))

    record(loop, feasible0, ev0)
    for it in range(1, settings.steps + 1):
        if not np.any(np.asarray(loop.stop) == int(Stop.RUNNING)):
            break
        loop, trial = _propose(loop, settings)
        ev, feasible, grad = run_eval(trial)
        loop, accepted = _accept(loop, trial, jnp.asarray(ev.value, dtype), grad,
                                 jnp.asarray(feasible), settings)
        record(loop, accepted, ev)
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
    ev_final = evaluate(apply(base, jnp.asarray(best_u, dtype)), objective, config, chunk)
    return Run(
        box=box, u0=np.asarray(u), u=best_u, value0=ev0.value, value=ev_final.value,
        result0=ev0.result, result=ev_final.result,
        iterations=np.asarray(loop.iterations), pg_norm=np.asarray(loop.pg_norm), stop=stop,
        history={k: np.stack(v) for k, v in history.items()},
        wall_s=time.perf_counter() - t0,
    )


# --------------------------------------------------------------------------- refinement


@dataclass(frozen=True)
class Refinement:
    """Outcome of :func:`refine`.

    Attributes:
        run: the optimiser :class:`Run` (objective: the cost).
        start: the start designs after projection into the box (N,).
        final: the refined designs (N,): each start's best ok point.
        projected: whether a start had to be moved into the box, (N,) bool.
        config: the (differentiable) settings used.
        settings: the optimiser settings used.
    """

    run: Run
    start: Design
    final: Design
    projected: np.ndarray
    config: Config
    settings: RefineSettings

    @property
    def best(self) -> int | None:
        """Index of the start whose final design has the lowest cost among ok ones."""
        cost = np.where(np.asarray(self.run.result.failure) == int(Failure.OK),
                        np.asarray(self.run.result.cost), np.inf)
        return None if not np.any(np.isfinite(cost)) else int(np.argmin(cost))


def refine(starts: Design, names: Sequence[str],
           bounds: Mapping[str, tuple[float, float]] | None = None,
           config: Config | None = None, settings: RefineSettings | None = None,
           log: Callable[[str], None] | None = None) -> Refinement:
    """Lower the Table 1 cost of N start designs by gradients, all at once.

    Args:
        starts: start designs, batched (N,) (a single design is one start).
        names: free parameters, e.g. ``("l3", "l4", "c4", "k")``.
        bounds: ``{name: (lo, hi)}``; defaults from :func:`default_bounds` of the first start.
        config: simulation settings.
        settings: optimiser settings.
        log: progress callback (see :func:`minimize`).

    Returns:
        A :class:`Refinement`; ``final`` equals ``start`` for a start that is not ok.

    Example:
        >>> import jax; jax.config.update("jax_enable_x64", True)
        >>> from strider_jax import make_design
        >>> ref = refine(make_design(), ("l3", "l4", "c4", "k"))  # doctest: +SKIP
        >>> ref.run.value0, ref.run.value  # doctest: +SKIP
    """
    if not starts.batch_shape:
        starts = jax.tree.map(lambda x: jnp.asarray(x)[None], starts)
    validate_design(starts)
    box = make_box(names, bounds, starts)
    u_raw = box.to_unit(box.values(starts))
    projected = np.any((u_raw < 0.0) | (u_raw > 1.0), axis=-1)
    run = minimize(starts, Objective.cost(), box, np.clip(u_raw, 0.0, 1.0), config, settings,
                   log)
    dtype = gradient_config(config).dtype
    start = box.apply(starts.astype(dtype), jnp.asarray(run.u0, dtype))
    final = box.apply(starts.astype(dtype), jnp.asarray(run.u, dtype))
    return Refinement(run=run, start=start, final=final, projected=projected,
                      config=gradient_config(config), settings=settings or RefineSettings())


def refinement_table(ref: Refinement, design_id: Any | None = None) -> Any:
    """One row per start: start and final design, cost terms before and after, outcome.

    Columns: ``start_id``, ``design_id``, ``start_<p>`` and ``final_<p>`` for every
    parameter, ``start_<c>`` and ``final_<c>`` for the cost and its terms, ``start_failure``
    and ``failure`` (categoricals of labels), ``iterations``, ``pg_norm`` (normalised
    coordinates), ``stop`` (categorical of :class:`Stop` labels), ``projected``,
    ``improved`` (final cost strictly lower, both ok) and ``best``.
    """
    import pandas as pd

    from strider_jax.design import design_to_columns
    from strider_jax.table import failure_categorical

    run = ref.run
    n = len(run.value)
    data: dict[str, Any] = {"start_id": np.arange(n, dtype=np.int64)}
    data["design_id"] = (np.arange(n) if design_id is None else np.asarray(design_id)).astype(
        np.int64)
    start_cols = design_to_columns(ref.start)
    final_cols = design_to_columns(ref.final)
    for name in PARAM_NAMES:
        data[f"start_{name}"] = np.asarray(start_cols[name], float)
    for name in PARAM_NAMES:
        data[f"final_{name}"] = np.asarray(final_cols[name], float)
    for name in COST_TERMS:
        data[f"start_{name}"] = np.asarray(getattr(run.result0, name), float)
        data[f"final_{name}"] = np.asarray(getattr(run.result, name), float)
    data["start_failure"] = failure_categorical(run.result0.failure)
    data["failure"] = failure_categorical(run.result.failure)
    data["iterations"] = run.iterations.astype(np.int64)
    data["pg_norm"] = run.pg_norm.astype(float)
    stop_labels = [s.label for s in Stop if s is not Stop.RUNNING]
    data["stop"] = pd.Categorical([Stop(int(s)).label for s in run.stop], categories=stop_labels)
    data["projected"] = np.asarray(ref.projected, bool)
    ok0 = np.asarray(run.result0.failure) == int(Failure.OK)
    ok1 = np.asarray(run.result.failure) == int(Failure.OK)
    data["improved"] = ok0 & ok1 & (data["final_cost"] < data["start_cost"])
    best = np.zeros(n, bool)
    if ref.best is not None:
        best[ref.best] = True
    data["best"] = best
    return pd.DataFrame(data)


def convergence_frame(run: Run) -> Any:
    """The convergence log in long form: one row per (step, start).

    Columns: ``step`` (0 = start), ``start_id``, ``value`` (F at the accepted point),
    ``best_value``, ``pg_norm``, ``alpha``, ``accepted``, ``trial_value`` and
    ``trial_failure`` (label) of the point evaluated at that step.
    """
    import pandas as pd

    from strider_jax.table import failure_categorical

    h = run.history
    t, n = h["value"].shape
    return pd.DataFrame({
        "step": np.repeat(np.arange(t), n).astype(np.int64),
        "start_id": np.tile(np.arange(n), t).astype(np.int64),
        "value": h["value"].ravel().astype(float),
        "best_value": h["best_value"].ravel().astype(float),
        "pg_norm": h["pg_norm"].ravel().astype(float),
        "alpha": h["alpha"].ravel().astype(float),
        "accepted": h["accepted"].ravel().astype(bool),
        "trial_value": h["trial_value"].ravel().astype(float),
        "trial_failure": failure_categorical(h["failure"].ravel()),
    })


def convergence_figure(frame: Any, best: int | None = None, title: str = "refinement") -> Any:
    """Best objective and projected-gradient norm against step, one line per start.

    Args:
        frame: :func:`convergence_frame` output.
        best: start to highlight.
        title: figure title.

    Returns:
        A matplotlib Figure (Agg; nothing is shown).
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9.0, 3.6), layout="constrained")
    ax_f, ax_g = fig.subplots(1, 2)
    for sid, rows in frame.groupby("start_id", sort=True):
        hl = best is not None and sid == best
        kw = {"color": "C3", "lw": 1.8, "zorder": 3} if hl else {"color": "0.55", "lw": 0.7}
        finite = np.isfinite(rows["best_value"].to_numpy())
        ax_f.plot(rows["step"][finite], rows["best_value"][finite], **kw)
        ax_g.plot(rows["step"], np.maximum(rows["pg_norm"], 1e-16), **kw)
    ax_f.set(xlabel="step", ylabel="best objective F", yscale="log", title=title)
    ax_g.set(xlabel="step", ylabel="projected-gradient norm", yscale="log",
             title="convergence (normalised box)")
    return fig
