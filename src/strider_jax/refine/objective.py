"""The refinement objective ``F = a J + sum_k b_k m_k + sum_k c_k (m_k - t_k)^2`` and its
derivatives, in two modes:

- reverse (:func:`value_and_gradient`): one compiled reverse-mode program
  (``jax.value_and_grad`` of :func:`~strider_jax.physics.simulate.simulate_step` under
  ``vmap``, through the fixed-length scan) for every choice of weights; ``dF/dp`` for every
  design parameter, one reverse pass a row;
- forward (:func:`values_and_jacobian`): ``F`` and any metrics with their derivatives along
  the ``P`` free parameters of a :class:`~strider_jax.refine.box.Box` (``jax.jacfwd``: ``P``
  tangents through one forward pass, the early-exit loop included). For few parameters and
  several rows of one design (a calibration's ``F``, targets and margins) it is the cheaper
  one: 0.17 s against 4.7 s for the 10 rows of a two-parameter lift-off calibration, and
  42 s of compile against 119 s (2-core CPU, 2026-12-25).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import Config, is_integer
from strider_jax.core.design import PARAM_NAMES, Design, check_design_shapes
from strider_jax.core.names import METRIC_NAMES
from strider_jax.physics.metrics import StepResult
from strider_jax.physics.simulate import simulate_step

if TYPE_CHECKING:
    from strider_jax.refine.box import Box

__all__ = [
    "COST_TERMS",
    "Evaluation",
    "Objective",
    "default_chunk",
    "forward_config",
    "gradient_config",
    "value_and_gradient",
    "values_and_jacobian",
]

COST_TERMS: tuple[str, ...] = ("cost", "cost_ratio", "cost_velocity", "cost_cg", "cost_stride")
"""The cost and its four weighted terms, as metric names."""

_N_METRICS = len(METRIC_NAMES)
_METRIC_INDEX = {name: i for i, name in enumerate(METRIC_NAMES)}
_PARAM_INDEX = {name: i for i, name in enumerate(PARAM_NAMES)}
_MAX_CHUNK = 1024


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
        z = np.zeros(_N_METRICS)
        return Objective(*(jnp.asarray(x, dtype) for x in (1.0, z, z, z)))

    @staticmethod
    def metric(name: str, dtype: Any = None) -> Objective:
        """``F = m_name`` (a Jacobian row)."""
        lin = np.zeros(_N_METRICS)
        lin[_metric_index(name)] = 1.0
        z = np.zeros(_N_METRICS)
        return Objective(*(jnp.asarray(x, dtype) for x in (0.0, lin, z, z)))

    @staticmethod
    def least_squares(targets: Mapping[str, float], sigma: Mapping[str, float],
                      dtype: Any = None) -> Objective:
        """``F = sum_k ((m_k - t_k) / sigma_k)^2 / 2`` over the named targets."""
        quad, target = np.zeros(_N_METRICS), np.zeros(_N_METRICS)
        for name, value in targets.items():
            i = _metric_index(name)
            s = float(sigma[name])
            if not (math.isfinite(s) and s > 0.0):
                raise ValueError(f"sigma of target {name} = {s!r} is invalid; allowed (0, inf)")
            if not math.isfinite(float(value)):
                raise ValueError(f"target {name} = {value!r} is not finite")
            quad[i], target[i] = 0.5 / s**2, float(value)
        z = np.zeros(())
        return Objective(*(jnp.asarray(x, dtype) for x in (z, np.zeros(_N_METRICS), quad, target)))

    def astype(self, dtype: Any) -> Objective:
        """Cast every field to ``dtype``."""
        return jax.tree.map(lambda x: jnp.asarray(x, dtype), self)

    def rows(self, n: int) -> Objective:
        """One objective a design for ``n`` designs: this one broadcast, or, where it is
        already one a design, this one after a check of its row count (a row beyond the
        last would be read as the last: JAX clamps out-of-range indices).

        Raises:
            ValueError: the fields are neither one objective's shapes, ``()`` and ``(K,)``,
                nor ``n`` rows of them, ``(n,)`` and ``(n, K)``.
        """
        if self.linear.ndim == 1:
            return _broadcast(self, n)
        shapes = {name: jnp.shape(getattr(self, name)) for name in
                  ("cost_weight", "linear", "quadratic", "target")}
        wanted = {"cost_weight": (n,), "linear": (n, _N_METRICS),
                  "quadratic": (n, _N_METRICS), "target": (n, _N_METRICS)}
        if shapes != wanted:
            raise ValueError(f"objective's fields have shapes {shapes}; allowed: one "
                             f"objective ((), ({_N_METRICS},)) or one for each of the {n} "
                             f"designs ({wanted})")
        return self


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
    def per_design(d: Design, o: Objective) -> tuple[jax.Array, jax.Array, StepResult]:
        fn = jax.value_and_grad(_objective_value, has_aux=True, allow_int=True)
        (value, result), g = fn(d, o, config)
        return value, jnp.stack([g.get(name) for name in PARAM_NAMES]), result

    return jax.vmap(per_design)(design, objective)


@dataclass(frozen=True)
class Evaluation:
    """Host-side values of :func:`value_and_gradient` for N designs.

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


def value_and_gradient(design: Design, objective: Objective, config: Config | None = None,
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
    check_design_shapes(design)
    n = design.batch_shape[0]
    design = design.astype(config.dtype)
    objective = objective.astype(config.dtype).rows(n)
    value, grad, result = _in_chunks(partial(_value_and_grad, config=config), n, chunk,
                                     design, objective)
    return Evaluation(value, grad, result)


def forward_config(config: Config | None = None) -> Config:
    """``config`` for forward-mode derivatives: no trajectory, the early exit on (a JVP goes
    through the while loop, which stops where the step ends)."""
    return (config or Config()).replace(early_exit=True, save_trajectory=False)


def values_and_jacobian(base: Design, u: Any, objective: Objective, box: Box,
                        names: Sequence[str] = (), config: Config | None = None,
                        chunk: int | None = None,
                        ) -> tuple[np.ndarray, np.ndarray, StepResult]:
    """``F`` and the metrics ``names`` of N designs with their derivatives along the box's
    normalised coordinates, by forward mode (module docstring).

    Args:
        base: the designs (N,); the box's parameters are set from ``u``.
        u: points in the box's normalised coordinates, (N, P).
        objective: one :class:`Objective` (broadcast) or one per design (N,).
        box: the free parameters and bounds.
        names: metrics to return beside ``F`` (their own derivatives too).
        config: settings; made forward-differentiable by :func:`forward_config`.
        chunk: rows per compiled call (the last padded); default :func:`default_chunk`.

    Returns:
        ``values`` (N, 1 + M): ``F`` then the metrics; ``jacobian`` (N, 1 + M, P),
        ``d values / d u``; the step results, fields (N,).
    """
    config = forward_config(config)
    config.check_runtime()
    if len(base.batch_shape) != 1:
        raise ValueError(f"base must have one batch axis (N,), got {base.batch_shape}")
    check_design_shapes(base)
    for name in names:
        _metric_index(name)
    n = base.batch_shape[0]
    u = jnp.asarray(u, config.dtype)
    if u.shape != (n, box.size):
        raise ValueError(f"u must have shape {(n, box.size)}, got {u.shape}")
    objective = objective.astype(config.dtype).rows(n)
    fn = partial(_values_and_jacobian, box=box, names=tuple(names), config=config)
    return _in_chunks(fn, n, chunk, base.astype(config.dtype), u, objective)


@partial(jax.jit, static_argnames=("box", "names", "config"))
def _values_and_jacobian(base: Design, u: jax.Array, objective: Objective, box: Box,
                         names: tuple[str, ...], config: Config,
                         ) -> tuple[jax.Array, jax.Array, StepResult]:
    def rows(x: jax.Array, b: Design, o: Objective) -> tuple[jax.Array, Any]:
        value, result = _objective_value(box.apply(b, x), o, config)
        out = jnp.stack([value, *(getattr(result, name) for name in names)])
        return out, (out, result)

    def per_design(b: Design, x: jax.Array, o: Objective) -> Any:
        jac, (out, result) = jax.jacfwd(rows, has_aux=True)(x, b, o)
        return out, jac, result

    return jax.vmap(per_design)(base, u, objective)


def _in_chunks(fn: Callable[..., Any], n: int, chunk: int | None, *trees: Any) -> Any:
    """``fn`` over the N rows of ``trees`` in calls of ``chunk`` rows (the last padded by
    repeating its last row: equal chunks share one program), as host arrays of N rows."""
    chunk = default_chunk(n) if chunk is None else chunk
    if not (is_integer(chunk) and chunk >= 1):
        raise ValueError(f"chunk = {chunk!r} is invalid; allowed: int >= 1")
    n_pad = -(-n // chunk) * chunk
    idx = np.minimum(np.arange(n_pad), n - 1)
    parts = [fn(*(_rows(tree, idx[start:start + chunk]) for tree in trees))
             for start in range(0, n_pad, chunk)]
    return jax.tree.map(lambda *xs: np.concatenate(xs)[:n], *jax.device_get(parts))
