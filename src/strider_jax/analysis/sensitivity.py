"""Local (autodiff) and global (Sobol) sensitivity of the step metrics to the design.

**Local.** At one design, the Jacobian ``J_{mp} = d metric_m / d param_p`` of every metric
with respect to every continuous design parameter, by ``jax.jacfwd`` through the whole
simulation (start-pose Newton solve, RK4, Hermite touchdown), or ``jax.jacrev`` with
``Config(early_exit=False)`` (reverse mode needs the scan path). It is shown as
elasticities

$$E_{mp} = \\frac{\\partial \\ln m}{\\partial \\ln p} = \\frac{p}{m}\\,J_{mp},$$

undefined (NaN) where ``p = 0`` or ``m = 0``. Units are those of the names: ``d
start_lean_deg / d phi0`` is in deg/rad, ``d step_time / d shank_angle0_deg`` in s/deg.

Inertias: where a link's inertia is not given, ``I_i = s m_i l_i^2 / 12``; the derivative
with respect to ``I_i`` is that of an inertia *added* at the link's CG, and the derivatives
with respect to ``l_i``, ``m_i`` and ``inertia_scale`` include the rod formula's change of
``I_i``. Where the inertia is given, ``I_i`` is independent of ``l_i`` and ``m_i``.

**Global.** Saltelli sampling and Sobol first-order ``S1`` and total ``ST`` indices with
bootstrap confidence intervals (SALib), over a box of parameter ranges, every sample run
through the batched engine. Failed designs are handled explicitly, never silently
dropped (see :data:`FAILED_POLICIES` and :func:`sobol_indices`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from strider_jax.core.config import Config, is_integer
from strider_jax.core.design import PARAM_NAMES, PARAMS, Design, design_to_columns
from strider_jax.core.failure import Failure
from strider_jax.core.names import METRIC_NAMES
from strider_jax.core.params import Box, check_names, check_sobol_n
from strider_jax.physics.simulate import simulate_step

__all__ = [
    "LocalSensitivity",
    "local_sensitivity",
    "default_local_params",
    "Box",
    "FAILED_POLICIES",
    "SobolIndices",
    "SobolResult",
    "box_from_spec",
    "sobol_sample",
    "sobol_indices",
    "sobol_analysis",
    "MIN_BLOCKS",
]


# --------------------------------------------------------------------------- local


@dataclass(frozen=True)
class LocalSensitivity:
    """The local sensitivity of every metric at one design.

    Attributes:
        params: differentiated parameter names, (P,).
        metrics: metric names, (M,).
        design: parameter values at the design, ``{name: value}`` (all parameters).
        values: metric values at the design, (M,).
        jacobian: ``d metric / d param``, (M, P) [unit of metric / unit of param].
        elasticity: ``(p / m) d metric / d param``, (M, P) [-]; NaN where undefined.
        failure: the design's outcome.
    """

    params: tuple[str, ...]
    metrics: tuple[str, ...]
    design: dict[str, float]
    values: np.ndarray
    jacobian: np.ndarray
    elasticity: np.ndarray
    failure: Failure

    def table(self, kind: str = "elasticity") -> pd.DataFrame:
        """``kind`` ("elasticity" or "jacobian") as a DataFrame, metrics x params."""
        if kind not in ("elasticity", "jacobian"):
            raise ValueError(f"kind = {kind!r} is invalid; allowed: elasticity|jacobian")
        data = self.elasticity if kind == "elasticity" else self.jacobian
        return pd.DataFrame(data, index=list(self.metrics), columns=list(self.params))

    def to_json(self) -> dict[str, Any]:
        """``{"design": {...}, "jacobian": {METRIC: {PARAM: ...}}, "elasticity": {...}}``."""
        def nested(a: np.ndarray) -> dict[str, dict[str, float]]:
            return {m: {p: float(a[i, j]) for j, p in enumerate(self.params)}
                    for i, m in enumerate(self.metrics)}

        return {"design": dict(self.design), "jacobian": nested(self.jacobian),
                "elasticity": nested(self.elasticity)}


def default_local_params(design: Design) -> tuple[str, ...]:
    """Every parameter whose value at ``design`` is finite (torque limits off are not)."""
    cols = design_to_columns(design)
    return tuple(n for n in PARAM_NAMES if math.isfinite(float(cols[n])))


def _with_params(base: Design, names: tuple[str, ...], theta: jax.Array) -> Design:
    """``base`` with the flat parameters ``names`` set to ``theta`` (P,), inertias as in
    the module doc (always given, rod part following ``l``, ``m`` and ``s``)."""
    design = base
    inertia_idx = []
    for k, name in enumerate(names):
        if PARAMS[name].field == "inertia":
            inertia_idx.append((PARAMS[name].index, k))
        else:
            design = design.set(name, theta[k])
    given = base.inertia_given
    rod = design.replace(inertia_given=jnp.zeros_like(given)).link_inertias()
    inertia = jnp.where(given, base.inertia, rod)
    resolved0 = base.link_inertias()
    for i, k in inertia_idx:
        inertia = inertia.at[i].add(theta[k] - jax.lax.stop_gradient(resolved0[i]))
    return design.replace(inertia=inertia, inertia_given=jnp.ones_like(given))


@partial(jax.jit, static_argnames=("names", "config", "mode"))
def _local_jit(base: Design, theta: jax.Array, names: tuple[str, ...], config: Config,
               mode: str) -> tuple[jax.Array, jax.Array, jax.Array]:
    def metrics(th: jax.Array) -> tuple[jax.Array, tuple[jax.Array, jax.Array]]:
        res = simulate_step(_with_params(base, names, th), config).result
        values = jnp.stack([getattr(res, m) for m in METRIC_NAMES])
        return values, (values, res.failure)

    jac_fn = jax.jacfwd if mode == "fwd" else jax.jacrev
    jac, (values, failure) = jac_fn(metrics, has_aux=True)(theta)
    return values, jac, failure


def local_sensitivity(design: Design, config: Config | None = None,
                      params: Sequence[str] | None = None,
                      mode: str = "fwd") -> LocalSensitivity:
    """Jacobian and elasticities of every metric at one design.

    Args:
        design: a single (unbatched) design.
        config: static settings (default :class:`Config`); ``mode="rev"`` runs it with
            ``early_exit=False`` (reverse mode cannot go through the while loop).
        params: parameters to differentiate (default :func:`default_local_params`).
        mode: ``"fwd"`` (``jax.jacfwd``, one JVP per parameter) or ``"rev"``
            (``jax.jacrev``, one VJP per metric).

    Returns:
        The :class:`LocalSensitivity`; check ``failure``: the derivatives of a failed
        step are those of its frozen final state, not of a step.

    Raises:
        ValueError: a batched design, an unknown or non-finite parameter, a bad mode.
    """
    from strider_jax.core.design import validate_design

    config = config or Config()
    config.check_runtime()
    if design.batch_shape:
        raise ValueError(f"local sensitivity takes one design; got batch {design.batch_shape}")
    if mode not in ("fwd", "rev"):
        raise ValueError(f"mode = {mode!r} is invalid; allowed: fwd|rev")
    validate_design(design)
    cols = {n: float(v) for n, v in design_to_columns(design).items()}
    names = tuple(default_local_params(design) if params is None else params)
    if not names:
        raise ValueError("no parameters to differentiate")
    check_names(names)
    for name in names:
        if not math.isfinite(cols[name]):
            raise ValueError(f"{name} = {cols[name]} is not finite and cannot be "
                             "differentiated; give it a finite value or leave it out")
    if mode == "rev":
        config = config.replace(early_exit=False)
    base = design.astype(config.dtype)
    theta = jnp.asarray([cols[n] for n in names], dtype=config.dtype)
    values, jac, failure = jax.device_get(_local_jit(base, theta, names, config, mode))
    values = np.asarray(values, dtype=float)
    jac = np.asarray(jac, dtype=float)
    p = np.asarray([cols[n] for n in names])
    with np.errstate(divide="ignore", invalid="ignore"):
        elas = jac * p[None, :] / values[:, None]
    elas = np.where((p[None, :] == 0.0) | (values[:, None] == 0.0), np.nan, elas)
    return LocalSensitivity(params=names, metrics=METRIC_NAMES, design=cols, values=values,
                            jacobian=jac, elasticity=elas, failure=Failure(int(failure)))


# --------------------------------------------------------------------------- global


FAILED_POLICIES: tuple[str, ...] = ("auto", "penalty", "drop-blocks", "error")
"""How failed designs enter the Sobol estimates:

- ``penalty``: use the stored values as they are: the cost is the finite failure penalty
  (``Config.failure_penalty``), every other metric its value at the frozen final state.
- ``drop-blocks``: Saltelli sampling evaluates blocks of ``D + 2`` (or ``2 D + 2``) designs
  per base sample; every block holding a failed design is removed whole, and the indices
  are estimated from the complete blocks (they describe the metric where the step
  succeeds). The number of blocks kept is reported.
- ``error``: raise if any design failed.
- ``auto`` (default): ``penalty`` for the cost (its definition covers failures),
  ``drop-blocks`` for every other metric.

The failure indicator ``failed`` (1 for a failed design) is always analysed on every
sample, so the parameters that drive failure are visible in any case.
"""


@dataclass(frozen=True)
class SobolIndices:
    """Sobol indices of one output.

    Attributes:
        output: metric name, or ``"failed"`` for the failure indicator.
        policy: the failed-design policy applied (``penalty``/``drop-blocks``/``all``).
        S1: first-order indices, (D,).
        S1_conf: half-width of their confidence interval, (D,).
        ST: total-order indices, (D,).
        ST_conf: half-width of their confidence interval, (D,).
        blocks_used: Saltelli blocks used.
        blocks_total: Saltelli blocks sampled.
        blocks_varying: used blocks in which the output takes more than one value (a 0/1
            indicator varies in few blocks where one outcome is rare).
        variance: variance of the output over the used samples [unit^2].
        S2: second-order indices (D, D) (upper triangle; NaN elsewhere), or None when no
            second-order samples were drawn.
        S2_conf: half-widths of their intervals, (D, D) or None.
    """

    output: str
    policy: str
    S1: np.ndarray
    S1_conf: np.ndarray
    ST: np.ndarray
    ST_conf: np.ndarray
    blocks_used: int
    blocks_total: int
    variance: float
    S2: np.ndarray | None = None
    S2_conf: np.ndarray | None = None
    blocks_varying: int | None = None

    @property
    def reliable(self) -> bool:
        """At least :data:`MIN_BLOCKS` and a quarter of the blocks entered the estimate, and
        the output varies in at least :data:`MIN_BLOCKS` of them (1 valid design in 96 gave
        the validity indicator ``S1 = ST = 0 +- 0`` for every parameter)."""
        varying = self.blocks_used if self.blocks_varying is None else self.blocks_varying
        return (self.blocks_used >= max(MIN_BLOCKS, self.blocks_total // 4)
                and varying >= MIN_BLOCKS)


MIN_BLOCKS = 16
"""Fewest Saltelli blocks for an estimate to count as reliable (see
:attr:`SobolIndices.reliable`); with fewer the bootstrap intervals are themselves noisy."""


@dataclass(frozen=True)
class SobolResult:
    """Sobol indices of several outputs over one box.

    Attributes:
        box: the sampled box.
        n: base samples N (a power of two).
        second_order: whether second-order samples were drawn.
        conf_level: confidence level of the intervals.
        n_designs: designs evaluated.
        n_failed: failed designs among them.
        failure_counts: ``{label: count}`` over all designs (``invalid``: samples that
            break a design rule and were not simulated).
        indices: ``{output: SobolIndices}``; outputs that could not be estimated (no
            complete block, or zero variance) are listed in ``skipped`` instead.
        skipped: ``{output: reason}``.
    """

    box: Box
    n: int
    second_order: bool
    conf_level: float
    n_designs: int
    n_failed: int
    failure_counts: dict[str, int]
    indices: dict[str, SobolIndices]
    skipped: dict[str, str]

    def table(self) -> pd.DataFrame:
        """Long table: output, param, S1, S1_conf, ST, ST_conf, policy, blocks_used,
        blocks_varying, reliable."""
        rows = []
        for out, ind in self.indices.items():
            for j, name in enumerate(self.box.names):
                rows.append({"output": out, "param": name, "S1": ind.S1[j],
                             "S1_conf": ind.S1_conf[j], "ST": ind.ST[j],
                             "ST_conf": ind.ST_conf[j], "policy": ind.policy,
                             "blocks_used": ind.blocks_used,
                             "blocks_varying": ind.blocks_varying, "reliable": ind.reliable})
        return pd.DataFrame(rows)

    def to_json(self) -> dict[str, Any]:
        """A JSON-able summary (indices per output and parameter, with intervals)."""
        return {
            "box": self.box.to_json(),
            "n": self.n, "second_order": self.second_order, "conf_level": self.conf_level,
            "n_designs": self.n_designs, "n_failed": self.n_failed,
            "failure_counts": self.failure_counts,
            "indices": {
                out: {"policy": ind.policy, "blocks_used": ind.blocks_used,
                      "blocks_total": ind.blocks_total, "blocks_varying": ind.blocks_varying,
                      "reliable": ind.reliable,
                      "variance": ind.variance,
                      **{key: {n: float(getattr(ind, key)[j])
                               for j, n in enumerate(self.box.names)}
                         for key in ("S1", "S1_conf", "ST", "ST_conf")},
                      **({} if ind.S2 is None else {
                          key: {f"{a},{b}": float(getattr(ind, key)[i, j])
                                for i, a in enumerate(self.box.names)
                                for j, b in enumerate(self.box.names) if j > i}
                          for key in ("S2", "S2_conf")})}
                for out, ind in self.indices.items()},
            "skipped": self.skipped,
        }


def _block_size(d: int, second_order: bool) -> int:
    return 2 * d + 2 if second_order else d + 2


def sobol_sample(box: Box, n: int, seed: int = 0, second_order: bool = False) -> np.ndarray:
    """Saltelli's extension of a scrambled Sobol sequence (SALib), (N * block, D).

    Rows come in blocks of ``D + 2`` (``2 D + 2`` with second order), one per base sample,
    in SALib's order, in the box's sampling coordinates (``ln p`` on log axes).

    Raises:
        ValueError: ``n`` not a power of two >= 2, or a non-integer seed.
    """
    from SALib.sample import sobol as salib_sobol

    check_sobol_n(n)
    if not is_integer(seed):
        raise ValueError(f"seed = {seed!r} is invalid; it must be an integer")
    return salib_sobol.sample(box.problem(), n, calc_second_order=second_order,
                              scramble=True, seed=int(seed))


def _salib_seed(seed: int) -> int:
    """SALib's bootstrap seed for ``seed``, in ``[1, 2**32 - 1]``: SALib ignores a seed of 0
    (it then draws the intervals from NumPy's global generator) and NumPy refuses one
    outside ``[0, 2**32)``."""
    return int(seed) % (2**32 - 1) + 1


def sobol_indices(box: Box, frame: pd.DataFrame, n: int, outputs: Sequence[str] | None = None,
                  failed: str = "auto", second_order: bool = False, conf_level: float = 0.95,
                  num_resamples: int = 200, seed: int = 0) -> SobolResult:
    """Sobol indices of ``outputs`` from the results of a :func:`sobol_sample`.

    Args:
        box: the sampled box.
        frame: results table with one row per sample, in sample order.
        n: base samples used for the sample.
        outputs: metrics to analyse (default: cost and every metric); the failure
            indicator ``failed`` is always added.
        failed: one of :data:`FAILED_POLICIES`.
        second_order: as passed to :func:`sobol_sample`.
        conf_level: confidence level of the bootstrap intervals, in (0, 1).
        num_resamples: bootstrap resamples.
        seed: bootstrap seed (any integer; :func:`_salib_seed` maps it to SALib's).

    Returns:
        The :class:`SobolResult`.

    Raises:
        ValueError: a bad policy, a row count that does not match ``n``, an unknown
            output, or ``failed="error"`` with failed designs.
    """
    from SALib.analyze import sobol as salib_analyze

    if failed not in FAILED_POLICIES:
        raise ValueError(f"failed = {failed!r} is invalid; allowed: {'|'.join(FAILED_POLICIES)}")
    if not 0.0 < conf_level < 1.0:
        raise ValueError(f"conf_level = {conf_level!r} is invalid; allowed range (0, 1)")
    d = len(box.names)
    block = _block_size(d, second_order)
    if len(frame) != n * block:
        raise ValueError(f"{len(frame)} results do not match n = {n} base samples of "
                         f"{block} designs each ({n * block})")
    outputs = list(METRIC_NAMES if outputs is None else outputs)
    for out in outputs:
        if out not in METRIC_NAMES:
            raise ValueError(f"unknown metric {out!r}; known: {', '.join(METRIC_NAMES)}")
    labels = frame["failure"].astype(object).to_numpy()
    if "invalid" in frame:
        labels = np.where(frame["invalid"].to_numpy(bool), "invalid", labels)
    labels = labels.astype(str)
    is_failed = labels != Failure.OK.label
    n_failed = int(is_failed.sum())
    if failed == "error" and n_failed:
        raise ValueError(f"{n_failed} of {len(frame)} designs failed and failed='error'; "
                         "use failed='auto', 'penalty' or 'drop-blocks'")
    complete = ~is_failed.reshape(n, block).any(axis=1)
    unsimulated = (labels == "invalid").reshape(n, block).any(axis=1)
    indices: dict[str, SobolIndices] = {}
    skipped: dict[str, str] = {}
    problem = box.problem()
    jobs = [("failed", is_failed.astype(float), "all")]
    for out in outputs:
        policy = failed
        if failed in ("auto", "error"):
            policy = "penalty" if (out == "cost" or failed == "error") else "drop-blocks"
        jobs.append((out, frame[out].to_numpy(float), policy))
    for out, y, policy in jobs:
        # a block holding a design that breaks a rule (not simulated, its output NaN: a
        # margin) is dropped whatever the policy; the cost has the penalty there
        valued = np.isfinite(y.reshape(n, block)).all(axis=1) | ~unsimulated
        keep = (complete if policy == "drop-blocks" else np.ones(n, dtype=bool)) & valued
        used = int(keep.sum())
        blocks = y.reshape(n, block)[keep]
        y_used = blocks.ravel()
        if used < 2:
            skipped[out] = f"only {used} complete Saltelli block(s) of {n}"
            continue
        if not np.all(np.isfinite(y_used)):
            skipped[out] = "non-finite values"
            continue
        var = float(np.var(y_used))
        if var <= 1e-300:
            skipped[out] = "the output does not vary over the box"
            continue
        res = salib_analyze.analyze(problem, y_used, calc_second_order=second_order,
                                    num_resamples=num_resamples, conf_level=conf_level,
                                    seed=_salib_seed(seed))
        s2 = np.asarray(res["S2"]) if second_order else None
        s2c = np.asarray(res["S2_conf"]) if second_order else None
        indices[out] = SobolIndices(output=out, policy=policy,
                                    S1=np.asarray(res["S1"]), S1_conf=np.asarray(res["S1_conf"]),
                                    ST=np.asarray(res["ST"]), ST_conf=np.asarray(res["ST_conf"]),
                                    blocks_used=used, blocks_total=n, variance=var, S2=s2,
                                    S2_conf=s2c, blocks_varying=int(
                                        (blocks.max(axis=1) > blocks.min(axis=1)).sum()))
    counts = pd.Series(labels).value_counts()
    return SobolResult(box=box, n=n, second_order=second_order, conf_level=conf_level,
                       n_designs=len(frame), n_failed=n_failed,
                       failure_counts={str(k): int(v) for k, v in counts.items()},
                       indices=indices, skipped=skipped)


Evaluate = Callable[[dict[str, np.ndarray], dict[str, Any], Config, int], pd.DataFrame]


def sobol_analysis(box: Box, n: int, base_settings: Mapping[str, Any] | None = None,
                   config: Config | None = None, outputs: Sequence[str] | None = None,
                   failed: str = "auto", second_order: bool = False, seed: int = 0,
                   chunk: int = 1024, conf_level: float = 0.95, num_resamples: int = 200,
                   evaluate: Evaluate | None = None) -> tuple[SobolResult, pd.DataFrame]:
    """Sample ``box``, run every sample through the batched engine, estimate indices.

    Args:
        box: parameter ranges.
        n: base samples (power of two); ``n (D + 2)`` designs are simulated.
        base_settings: fixed design overrides (flat names) applied to every sample.
        config: static settings.
        outputs: metrics analysed (default all).
        failed: policy for failed designs, :data:`FAILED_POLICIES`.
        second_order: also draw second-order samples (``n (2 D + 2)`` designs).
        seed: sampling and bootstrap seed (integer).
        chunk: designs per engine call.
        conf_level: confidence level.
        num_resamples: bootstrap resamples.
        evaluate: ``evaluate(columns, base_settings, config, chunk) -> DataFrame``
            (default :func:`strider_jax.sweep.evaluate`, the batched sweep engine).

    Returns:
        ``(result, frame)``: the indices and the table of every sample, in sample order.
        Samples that break a design rule (``c_i > l_i``; :func:`strider_jax.sweep.
        invalid_mask`) are not simulated: their row has ``invalid = True``, no failure
        label, NaN metrics and the failure penalty as cost, and they count as failed
        designs in every policy (:data:`FAILED_POLICIES`).
    """
    config = config or Config()
    config.check_runtime()
    if not (is_integer(chunk) and chunk >= 1):
        raise ValueError(f"chunk = {chunk!r} is invalid; allowed: int >= 1")
    from strider_jax.core.design import make_design
    from strider_jax.sweep import evaluate as sweep_evaluate
    from strider_jax.sweep import invalid_mask
    from strider_jax.tables.frames import FAILURE_DTYPE

    x = sobol_sample(box, n, seed, second_order)
    columns = box.to_params(x)
    base_settings = dict(base_settings or {})
    overlap = set(base_settings) & set(box.names)
    if overlap:
        raise ValueError(f"{', '.join(sorted(overlap))} both fixed and sampled")
    invalid, _ = invalid_mask(columns, make_design(base_settings))
    valid = np.flatnonzero(~invalid)
    if valid.size == 0:
        raise ValueError("every sampled design is invalid (e.g. c_i > l_i everywhere in the "
                         "box); narrow the box")
    run = evaluate or sweep_evaluate
    part = run({k: v[valid] for k, v in columns.items()}, base_settings, config,
               min(chunk, valid.size))
    frame = pd.DataFrame({"design_id": np.arange(len(x)), **columns})
    for col in part.columns:
        if col not in frame.columns:  # a design not simulated is no valid step (a bool
            empty = False if part[col].dtype == bool else np.nan  # NaN would read True)
            frame[col] = pd.Series(empty, index=frame.index, dtype=part[col].dtype
                                   if col != "failure" else FAILURE_DTYPE)
    for col in part.columns:
        if col != "design_id":
            frame.loc[valid, col] = part[col].to_numpy()
    frame.loc[invalid, "cost"] = config.failure_penalty
    frame["invalid"] = invalid
    result = sobol_indices(box, frame, n, outputs, failed, second_order, conf_level,
                           num_resamples, seed)
    return result, frame


# --------------------------------------------------------------------------- spec files


def box_from_spec(path: str | Path) -> tuple[Box, dict[str, Any], Config]:
    """The parameter box, fixed design settings and Config of a sweep spec (TOML).

    The spec is read and validated by :func:`strider_jax.sweep.load_spec`. Each crossed
    axis contributes its range: ``[start, stop]`` of a linspace (log-uniform with
    ``scale = "log"``), the smallest and largest of explicit ``values``, ``[low, high]``
    of a random axis (log-uniform for ``"log-uniform"``); each parameter of a
    ``[sample]`` block its ``[low, high]`` and scale. An axis with a single value is a
    fixed setting. Sobol sampling treats every range as independent and uniform (in
    ``ln p`` on log ranges), whatever the spec's own sampler.

    Returns:
        ``(box, fixed design settings, config)``.

    Raises:
        ValueError: an invalid spec (the sweep's message, naming the key).
    """
    from strider_jax.sweep import load_spec

    spec = load_spec(path)
    ranges: dict[str, tuple[float, float, bool]] = {}
    fixed = dict(spec.design_settings)
    for param in spec.sample.params if spec.sample else ():
        ranges[param.name] = (param.low, param.high, param.scale == "log")
    for axis in spec.axes:
        t = axis.table
        if axis.kind == "linspace":
            lo, hi, lg = t["start"], t["stop"], t.get("scale") == "log"
        elif axis.kind == "random":
            lo, hi, lg = t["low"], t["high"], t["random"] == "log-uniform"
        else:
            lo, hi, lg = float(np.min(axis.values)), float(np.max(axis.values)), False
        if lo == hi:
            fixed[axis.name] = float(lo)
        else:
            ranges[axis.name] = (float(lo), float(hi), bool(lg))
    names = tuple(ranges)
    box = Box(names, tuple(ranges[n][0] for n in names), tuple(ranges[n][1] for n in names),
              tuple(ranges[n][2] for n in names))
    return box, fixed, spec.config()
