"""``[sample] method = "valid"``: many distinct valid designs for a simulation budget.

Over the unit box of the sampled parameters (each ``[low, high]`` mapped to ``[0, 1]``,
linearly or on a log scale as for the other methods), the sweep runs in **rounds** of
``round`` designs, each round one chunk of the results directory:

1. rounds ``0 .. start/round - 1``: the scrambled Sobol' points ``0 .. start - 1`` (the
   same points ``method = "sobol"`` gives), ``found_by = "sobol"``;
2. every later round, from the rows of all earlier rounds:

   * ``found_by = "neighbour"``: a valid design (``valid``: every margin > 0) chosen with
     weight ``1 / (1 + v)``, ``v`` the valid designs within ``SPREAD_RADIUS`` of it in the
     unit box (so sparse parts of the valid set are sampled first), moved by a normal step
     of scale ``sigma`` per unit axis, reflected back into the box;
   * ``found_by = "near_valid"``: the same step around the ``max(4, round // 16)`` rows
     with the smallest margin violation ``sum_i max(0, -margin_i / s_i)`` (``s_i`` the
     median ``|margin_i|`` over the rows, so every margin counts in its own scale): a share
     ``NEAR_SHARE`` of the round around such rows farther than ``SPREAD_RADIUS`` from every
     valid design (where other parts of the valid set may begin), and the whole round
     while no valid design is known;
   * ``found_by = "sobol"``: a fraction ``explore`` of each round continues the Sobol'
     sequence (points ``start, start + 1, ...``), so valid regions not yet found can be.

   ``sigma`` starts at ``SIGMA0`` and adapts (a 1/2-success rule): after each round it
   grows by ``SIGMA_STEP`` when more than ``TARGET_RATE`` of that round's neighbour
   designs were valid, else shrinks by it, kept in ``[2 distance, SIGMA_MAX]``.

**Distinctness.** A proposal within ``distance`` (Euclidean, unit box; default 0.02, e.g.
2 cm of a 1 m length range) of any design already simulated or proposed is drawn again, as
is one that breaks a parameter rule (``c_i <= l_i``); duplicates are never simulated, so
every row is a distinct design. :func:`distinct_count` applies the same rule to any table
(for a fair count of another sample's valid designs).

**Resume.** A round depends only on the seed, the round index and the rows of the earlier
rounds, so a resumed or recomputed round is the same round. The sweep is written like any
other (same columns, one chunk per round) plus ``found_by`` and ``round``.

The budget ``n`` counts simulated designs (forward simulations); proposing costs no
simulation.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from strider_jax.core.names import MARGIN_NAMES
from strider_jax.sweep.axes import VALID_KEYS, ValidSampling, parse_valid
from strider_jax.sweep.store import SAMPLER_COLUMNS

__all__ = ["ValidSampling", "VALID_KEYS", "parse_valid", "to_unit", "from_unit",
           "margin_violation", "distinct_count", "plan_round", "run_valid_sweep",
           "SAMPLER_COLUMNS", "SIGMA0", "SIGMA_MAX", "SIGMA_STEP", "TARGET_RATE",
           "SPREAD_RADIUS", "NEAR_SHARE"]

SIGMA0 = 0.08
"""First neighbour step scale, unit box [-]."""
SIGMA_MAX = 0.25
SIGMA_STEP = 1.25
TARGET_RATE = 0.5
NEAR_SHARE = 0.0
"""Share of a round proposed around nearly valid designs away from the known valid ones.
Off: on the main job's box (seed 0) a share of 0.125 gave 286 valid designs of 1024
(28 %) against 332 (32 %) without, for a front hypervolume of 0.273 against 0.269."""
SPREAD_RADIUS = 0.1
"""Radius in the unit box within which valid designs count as neighbours of a parent."""
_MARGINS = MARGIN_NAMES


def to_unit(params: Sequence[Any], columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """Parameter values to the unit box, (m, d): the inverse of ``SampleParam.from_unit``."""
    out = []
    for p in params:
        x = np.asarray(columns[p.name], float)
        if p.scale == "log":
            out.append((np.log(x) - np.log(p.low)) / (np.log(p.high) - np.log(p.low)))
        else:
            out.append((x - p.low) / (p.high - p.low))
    return np.stack(out, axis=1) if out else np.empty((0, 0))


def from_unit(params: Sequence[Any], unit: np.ndarray) -> dict[str, np.ndarray]:
    """Unit-box points (m, d) to ``{name: (m,)}`` parameter values."""
    return {p.name: p.from_unit(unit[:, j]) for j, p in enumerate(params)}


def margin_violation(margins: Mapping[str, np.ndarray]) -> np.ndarray:
    """``sum_i max(0, -margin_i / s_i)``, ``s_i`` the median ``|margin_i|`` over the rows,
    (N,) >= 0; 0 exactly where every margin is > 0 or >= 0 (module docstring)."""
    total = None
    for name in _MARGINS:
        m = np.nan_to_num(np.asarray(margins[name], float), nan=-1.0, neginf=-1.0)
        scale = max(float(np.median(np.abs(m))) if len(m) else 1.0, 1e-12)
        term = np.maximum(0.0, -m / scale)
        total = term if total is None else total + term
    return total if total is not None else np.zeros(0)


def distinct_count(unit: np.ndarray, distance: float) -> int:
    """Designs (rows of ``unit`` (N, d)) that count once under the distinctness rule:
    greedily in row order, a row counts unless it is within ``distance`` (Euclidean) of a
    row already counted."""
    kept: list[np.ndarray] = []
    for x in np.asarray(unit, float):
        if kept and np.min(np.linalg.norm(np.array(kept) - x, axis=1)) < distance:
            continue
        kept.append(x)
    return len(kept)


def sigma_schedule(rates: Sequence[float | None]) -> float:
    """The neighbour step scale after rounds with neighbour-valid ``rates`` (None: a round
    without neighbour designs, no change)."""
    sigma = SIGMA0
    for rate in rates:
        if rate is None:
            continue
        sigma = sigma * SIGMA_STEP if rate > TARGET_RATE else sigma / SIGMA_STEP
        sigma = min(max(sigma, 0.0), SIGMA_MAX)
    return sigma


def _sobol_unit(block: Any, start: int, stop: int) -> np.ndarray:
    from strider_jax.sweep.axes import SampleBlock, _UnitSampler

    sobol = SampleBlock(method="sobol", n=max(stop, 1), seed=block.seed, params=block.params)
    return _UnitSampler(sobol).points(start, stop)


def plan_round(block: Any, index: int, prior: Mapping[str, np.ndarray] | None,
               rule_check: Any = None) -> tuple[dict[str, np.ndarray], np.ndarray, float]:
    """The designs of round ``index``.

    Args:
        block: the ``[sample]`` block (``block.valid``: :class:`ValidSampling`).
        index: the round.
        prior: columns of every row of rounds ``< index``: the sampled parameters, every
            ``margin_*``, ``valid``, ``found_by``, ``round`` (None for a start round).
        rule_check: ``columns -> (m,) bool`` marking designs that break a parameter rule.

    Returns:
        ``({name: (round,)}, found_by (round,) str, sigma)``.
    """
    vs: ValidSampling = block.valid
    r = vs.round
    if (index + 1) * r <= vs.start:
        unit = _sobol_unit(block, index * r, (index + 1) * r)
        return from_unit(block.params, unit), np.full(r, "sobol", object), 0.0
    from scipy.spatial import cKDTree

    assert prior is not None
    known = to_unit(block.params, prior)
    valid = np.asarray(prior["valid"], bool)
    rounds = np.asarray(prior["round"], int)
    found = np.asarray(prior["found_by"]).astype(str)
    rates = []
    for k in range(vs.start // r, index):
        sel = (rounds == k) & (found == "neighbour")
        rates.append(float(valid[sel].mean()) if sel.any() else None)
    sigma = max(sigma_schedule(rates), 2.0 * vs.distance)
    rng = np.random.default_rng([block.seed, index])

    n_explore = int(round(vs.explore * r))
    first = vs.start + (index - vs.start // r) * n_explore
    explore = _sobol_unit(block, first, first + n_explore) if n_explore else np.empty((0,
                                                                                      known.shape[1]))
    score = margin_violation({m: prior[m] for m in _MARGINS})
    k_near = max(4, r // 16)
    if valid.any():
        parents = known[valid]
        near = cKDTree(parents).query_ball_point(parents, SPREAD_RADIUS, return_length=True)
        weight = 1.0 / np.asarray(near, float)  # near counts the parent itself
        # the nearly valid designs away from every known valid one: where new parts of the
        # valid set may start
        away = ~valid & (cKDTree(parents).query(known, k=1)[0] > SPREAD_RADIUS)
        order = np.flatnonzero(away)[np.argsort(score[away], kind="stable")][:k_near]
        near_parents = known[order]
    else:
        parents = known[np.argsort(score, kind="stable")[:k_near]]
        weight = np.ones(len(parents))
        near_parents = np.empty((0, known.shape[1]))
    weight = weight / weight.sum()

    accepted: list[np.ndarray] = []
    labels: list[str] = []
    tree = cKDTree(known)

    def take(cands: np.ndarray, tag: str, limit: int) -> None:
        ok = tree.query(cands, k=1)[0] >= vs.distance
        if rule_check is not None and ok.any():
            ok &= ~np.asarray(rule_check(from_unit(block.params, cands)), bool)
        for x in cands[ok]:
            if len(labels) >= limit:
                return
            if accepted and np.min(np.linalg.norm(np.array(accepted) - x, axis=1)) < vs.distance:
                continue
            accepted.append(x)
            labels.append(tag)

    def around(centres: np.ndarray, w: np.ndarray, tag: str, limit: int) -> None:
        for _ in range(50):
            if len(labels) >= limit or not len(centres):
                return
            m = 4 * (limit - len(labels))
            pick = rng.choice(len(centres), size=m, p=w)
            cands = centres[pick] + sigma * rng.standard_normal((m, known.shape[1]))
            cands = 1.0 - np.abs(1.0 - np.abs(cands))  # reflect into [0, 1]
            take(np.clip(cands, 0.0, 1.0), tag, limit)

    take(explore, "sobol", n_explore)
    if len(near_parents) and NEAR_SHARE > 0.0:
        n_near = int(round(NEAR_SHARE * r))
        around(near_parents, np.full(len(near_parents), 1.0 / len(near_parents)),
               "near_valid", len(labels) + n_near)
    around(parents, weight, "neighbour" if valid.any() else "near_valid", r)
    fill = 0
    while len(labels) < r:  # the neighbourhoods are full: continue the Sobol' sequence
        more = _sobol_unit(block, first + n_explore + fill, first + n_explore + fill + r)
        take(more, "sobol", r)
        fill += r
    unit = np.array(accepted[:r])
    return from_unit(block.params, unit), np.array(labels[:r], object), sigma


def _with_sampler_columns(table: Any, found_by: np.ndarray, index: int) -> Any:
    import pyarrow as pa

    meta = table.schema.metadata
    table = table.append_column("found_by", pa.array(found_by.astype(str)).dictionary_encode())
    table = table.append_column("round", pa.array(np.full(table.num_rows, index, np.int32)))
    return table.replace_schema_metadata(meta)


def _prior_columns(frame: Any, names: Sequence[str]) -> dict[str, np.ndarray]:
    keys = (*names, *_MARGINS, "valid", "found_by", "round")
    return {k: frame[k].to_numpy() for k in keys}


def run_valid_sweep(spec: Any, out_dir: str | Path, *, precision: str | None = None,
                    devices: int | Sequence[Any] | None = None, quiet: bool = False,
                    force_new: bool = False) -> Any:
    """Run (or resume) a ``method = "valid"`` sweep into ``out_dir``, round by round.

    Called by :func:`strider_jax.sweep.run_sweep` for such a spec; arguments as there
    (the chunk is the round size).

    Raises:
        ValueError: as :func:`~strider_jax.sweep.run_sweep`; also crossed ``[axes]`` or a
            multi-process run (the rounds depend on each other).
    """
    call_t0 = time.perf_counter()
    import pandas as pd

    from strider_jax.sweep import distributed, results, store
    from strider_jax.sweep.folder import finalize, plan
    from strider_jax.sweep.kernel import Kernel, invalid_mask, select_devices
    from strider_jax.sweep.pipeline import Pipeline
    from strider_jax.sweep.summary import SweepSummary

    block = spec.sample
    vs: ValidSampling = block.valid
    if spec.axes:
        raise ValueError("[sample] method = \"valid\" cannot be crossed with [axes]: put every "
                         "swept parameter in [sample.params]")
    config = spec.config(precision)
    config.check_runtime()
    base = spec.base_design(precision)
    devs = select_devices(devices)
    info = distributed.process_info()
    if info.count > 1:
        raise ValueError("[sample] method = \"valid\" runs in one process (each round needs "
                         "the earlier ones); run it without --distributed")
    out = Path(out_dir)
    spec_hash = spec.hash(precision)
    chunk, n_chunks, missing, run_lock = plan(out, spec, config, spec_hash, vs.round,
                                                      devs, info, force_new, quiet)
    try:
        names = tuple(spec.axis_names)
        kernel = Kernel(config, names, devs, chunk)
        pipe = Pipeline(kernel, base, spec.invalid, spec.robust, spec.tolerances)
        meta = {"spec_hash": spec_hash, "precision": config.precision.value}
        started, t0 = store.now("microseconds"), time.perf_counter()
        frames: list[Any] = []
        loaded = False
        computed = 0
        first_chunk_s = None
        from tqdm.auto import tqdm

        bar = tqdm(total=len(missing) * chunk, unit="designs", unit_scale=True,
                   desc=f"{spec.name} (valid sampling)", disable=quiet, dynamic_ncols=True)

        def rules(cols: Mapping[str, np.ndarray]) -> np.ndarray:
            return invalid_mask(cols, pipe.base)[0]

        try:
            for index in sorted(missing):
                prior = None
                if (index + 1) * chunk > vs.start:
                    if not loaded:  # every round on disk, then each one computed here
                        frames = [results.load(out)]
                        loaded = True
                    prior_frame = pd.concat(frames, ignore_index=True)
                    prior_frame = prior_frame[prior_frame["design_id"] < index * chunk]
                    prior = _prior_columns(prior_frame.sort_values("design_id", kind="stable"),
                                           names)
                cols, found_by, sigma = plan_round(block, index, prior, rules)
                start = index * chunk
                ids = np.arange(start, start + chunk, dtype=np.int64)
                batch = pipe.dispatch(index, start, ids, cols)
                data = pipe.collect(batch)
                table = pipe.table(batch, data, {**meta, "round": index, "sigma": sigma})
                table = _with_sampler_columns(table, found_by[batch.ids - start], index)
                store.write_chunk(table, store.chunk_path(out, index))
                if loaded:
                    frames.append(results.table_frame(results.restore_constants(
                        table, columns=[*table.column_names]), sort=False))
                computed += 1
                if first_chunk_s is None:
                    first_chunk_s = time.perf_counter() - t0
                bar.update(chunk)
            interrupted = False
        except BaseException:  # an interrupted run is recorded too, then goes on failing
            interrupted = True
            raise
        finally:
            bar.close()
            elapsed = time.perf_counter() - t0
            rate = computed * chunk / elapsed if elapsed > 0 else 0.0
            try:
                store.write_run_record(out, started, {
                    **distributed.describe(info, devs), "chunk": chunk,
                    "chunks_computed": computed, "designs_computed": computed * chunk,
                    "elapsed_s": elapsed, "first_chunk_s": first_chunk_s,
                    "designs_per_s": rate, "interrupted": interrupted,
                    "compile_count": kernel.compile_count,
                    "precision": config.precision.value, "engine": kernel.engine,
                    "method": "valid"})
            except OSError:
                if not interrupted:  # else the interruption's own error goes on
                    raise
        complete, n_best, best_s = finalize(out, spec, config, base, n_chunks, devs)
        counts = results.failure_counts(out)
        best = results.top_designs(out, 5) if counts["rows"] else pd.DataFrame()
        return SweepSummary(
            out_dir=str(out), name=spec.name, spec_hash=spec_hash,
            precision=config.precision.value, axes=names, n_designs=spec.n_designs,
            chunk=chunk, n_chunks=n_chunks, chunks_done=counts["chunks"], rows=counts["rows"],
            invalid=counts["invalid"], invalid_by=counts["invalid_by"],
            valid=counts["valid"], failures=counts["failures"], computed_chunks=computed,
            computed_designs=computed * chunk, elapsed_s=elapsed,
            designs_per_s=rate, complete=complete, interrupted=False,
            devices=tuple(str(d) for d in devs), process_index=info.index,
            process_count=info.count, compile_count=kernel.compile_count,
            best_trajectories=n_best, best_trajectories_s=best_s,
            total_s=time.perf_counter() - call_t0, best=best,
        )
    finally:
        run_lock.release()
