"""Robust refinement by gradients against derivative-free baselines: one script, one run,
one machine, the same problem and the same budget (issue 15, item 4).

**Problem** (:mod:`strider_jax.refine.robust`): over the free parameters (default
``l3, l4, c4, k, shank_angle0_deg, cg_offset`` in :data:`~strider_jax.refine.robust.ROBUST_BOUNDS`,
normalised to ``[0, 1]``), minimise ``robust_cost`` over ``S`` perturbed copies (common
random numbers) subject to every scaled margin of the nominal design and of every copy
``>= delta`` and every CG on its link; the same JAX forward model for every method.

**Methods**, the same N starts each:

* ``gradient``: :func:`~strider_jax.refine.robust.refine_robust` (augmented Lagrangian,
  projected quasi-Newton; all starts vmapped);
* ``nelder_mead``: SciPy Nelder-Mead with bounds, one start after another;
* ``cma``: CMA-ES (the ``cma`` package), ``sigma0 = 0.1`` of the box, bounds [0, 1], its
  population evaluated in one batched call;
* ``random``: uniform random search over the box, all starts batched.

With ``--lockstep`` (for a GPU, where one call of N starts costs about what one start's
does) Nelder-Mead and CMA-ES run all N starts side by side: every start's next
evaluation(s) go into one batched call (:func:`_lockstep`; CMA-ES by ask/tell across the
N strategies). Each start's sequence of points is the same as without it; only the
calls are merged.

The derivative-free methods minimise the exact-penalty merit
``robust_cost + PENALTY sum_j max(0, -c_j)`` (a point meeting every constraint has merit
``robust_cost``) on the jitted, ``early_exit`` forward. Each returns, by the rule the
gradient method uses (:func:`~strider_jax.refine.robust.validity_slack`), the point with the
lowest ``robust_cost`` among those it evaluated whose nominal design and every copy make a
valid step (every constraint met up to its safety offset), else its lowest-merit point.

**Budget**, per start, in forward-simulation equivalents ``B``: a derivative-free method
gets ``B`` merit evaluations; the gradient method ``floor(B / r)`` value-and-gradient
evaluations, with ``r`` the measured wall time of one value-and-gradient call of all N
starts over that of one forward call of all N starts (both compiled, same batch; medians
of 5 alternating calls, so that a change of load hits both alike).

**Scoring**: every returned design is evaluated by
:func:`~strider_jax.robust.objective.evaluate_robust` with the same draws; per method the median and
best ``robust_cost``, median and lowest ``p_valid``, the fraction of valid nominal steps
and the wall time (compilation outside: each baseline's batch shape is compiled before
its clock starts, the gradient method's by the timing of ``r``). The JSON's ``summary`` holds
``gradient_median_robust_cost``, ``best_baseline_median_robust_cost`` (the lowest median
among the baselines), ``gradient_wall_s``, ``best_baseline_wall_s`` (that baseline's),
``min_p_valid`` (the lowest ``p_valid`` of the gradient method's designs) and the ratio
``r``.

Usage::

    PYTHONPATH=src python benchmarks/refine_robust_baselines.py --starts 8 --samples 16 \\
        --budget 300 --t-max 1.2 --device cpu --table /tmp/refined
    strider crosscheck --model 3d --from /tmp/refined --top 8 --json   # the 3D check
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import platform
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

PENALTY = 10.0
METHODS = ("gradient", "nelder_mead", "cma", "random")


def _starts(args: argparse.Namespace, box: Any, config: Any, rs: Any) -> Any:
    """N starts: a sweep's best designs re-ranked by robust cost, else random valid points."""
    from strider_jax import make_design
    from strider_jax.refine.robust import random_valid_starts, starts_by_robust_cost

    if args.source:
        from strider_jax.crosscheck.confirm import designs_from_dir

        cand, _, _, _ = designs_from_dir(args.source, top=4 * args.starts)
        design, _ = starts_by_robust_cost(cand.astype(config.dtype), args.starts, config=config,
                                          settings=rs)
        return design
    base = make_design({}, dtype=config.dtype)
    return random_valid_starts(box, base, args.starts, seed=args.seed, config=config,
                               tries=args.tries, batch=256)


def _call_times(calls: list[tuple[Any, tuple]], repeat: int = 5
                ) -> tuple[list[float], list[float]]:
    """Per call ``(median wall of repeat runs, first-call wall)`` [s]: the calls alternate
    (``a b a b ...``) so that a change of the machine's load hits them alike; the first call
    of each includes its compilation."""
    import jax

    first, runs = [], [[] for _ in calls]
    for fn, a in calls:
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*a))
        first.append(time.perf_counter() - t0)
    for _ in range(repeat):
        for k, (fn, a) in enumerate(calls):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*a))
            runs[k].append(time.perf_counter() - t0)
    return [float(np.median(r)) for r in runs], first


def _summ(cost: np.ndarray, p_valid: np.ndarray, valid: np.ndarray, wall: float,
          evals: Any) -> dict[str, Any]:
    return {"median_robust_cost": float(np.median(cost)), "best_robust_cost": float(cost.min()),
            "median_p_valid": float(np.median(p_valid)), "min_p_valid": float(p_valid.min()),
            "fraction_valid": float(np.mean(valid)), "wall_s": float(wall),
            "evaluations_per_start": evals, "robust_cost": cost.tolist(),
            "p_valid": p_valid.tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=64)
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--budget", type=int, default=200, help="forward equivalents per start")
    ap.add_argument("--t-max", type=float, default=1.5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--source", default=None, help="sweep/robust/refine directory of starts")
    ap.add_argument("--tries", type=int, default=16,
                    help="random valid starts: batches of 256 box points at most")
    ap.add_argument("--derivatives", choices=("differences", "forward", "reverse"),
                    default="differences",
                    help="the gradient method's derivatives (default differences, "
                         "refine_robust's)")
    ap.add_argument("--also-reverse", action="store_true",
                    help="also time the reverse pass (r beside the gradient method's)")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--lockstep", action="store_true",
                    help="run the Nelder-Mead and CMA-ES starts side by side, one batched "
                         "call per round (for a GPU)")
    ap.add_argument("--device", default=None, help="label of the results file (cpu, h100..)")
    ap.add_argument("--out", default=None, help="JSON path (default benchmarks/results/...)")
    ap.add_argument("--table", default=None,
                    help="also write DIR/refine.parquet, the gradient method's refinement "
                         "table, for `strider crosscheck --model 3d --from DIR`")
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    from strider_jax.core.config import Config
    from strider_jax.refine import constrained
    from strider_jax.refine.robust import (
        RobustSettings,
        cached_batch_problem,
        cached_problem,
        derivative_config,
        problem_key,
        refine_robust,
        robust_box,
        robust_problems,
        robust_refinement_table,
        validity_slack,
    )
    from strider_jax.robust.objective import evaluate_robust
    from strider_jax.robust.perturb import unit_draws
    from strider_jax.robust.tolerances import Tolerances

    t_all = time.perf_counter()
    load_start = _load()
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    config = Config(t_max=args.t_max)
    rs = RobustSettings(samples=args.samples, seed=args.seed)
    tol = Tolerances()
    box = robust_box()
    starts = _starts(args, box, config, rs)
    n = starts.batch_shape[0]
    print(f"[{time.perf_counter() - t_all:.0f} s] {n} starts", flush=True)
    dtype = config.dtype
    u0 = np.clip(box.to_unit(box.values(starts)), 0.0, 1.0)
    draws = unit_draws(rs.samples, rs.seed, dtype)
    key = problem_key(rs)
    mode = args.derivatives
    rs = rs.replace(solver=rs.solver.replace(derivatives=mode))
    # every method's forward: the fastest forward engine (Config(engine="auto")), the one
    # refine_robust's value-only trials run on
    forward_config = config.replace(early_exit=True, save_trajectory=False)
    values, grad_fun, batched = robust_problems(box, tol, config, key, mode)

    slack = jnp.asarray(validity_slack(rs), dtype)

    @jax.jit
    def merit_of(f: Any, c: Any) -> Any:
        viol = jnp.sum(jnp.maximum(0.0, -c), axis=-1)
        return f + PENALTY * viol, f, jnp.sum(jnp.maximum(0.0, -c - slack), axis=-1)

    def merit(u: Any, base: Any) -> Any:
        return merit_of(*values(jnp.clip(u, 0.0, 1.0), base))

    u0j = jnp.asarray(u0, dtype)
    t_fwd = t_vg = first_fwd = first_vg = ratio = t_xla = math.nan
    grad_evals = 0
    reverse_timing: dict[str, float] = {}
    if "gradient" in methods:  # r is what the gradient method's budget needs
        m = np.shape(values(u0j, starts)[1])[-1]  # the kernel engine is host-side
        lam = jnp.zeros((n, m), dtype)
        # the program refine_robust runs (one call of all N starts: ALSettings.chunk = 0)
        rho = jnp.full((n,), 10.0, dtype)
        if mode == "differences":  # as refine_robust pays it: the trial's forward, then
            # the P neighbours of every start in one call
            def vg(u: Any, a: Any, lm: Any, r: Any) -> Any:
                return constrained.difference_evaluate(values, u, a, lm, r,
                                                       step=rs.solver.fd_step,
                                                       at=values(u, a))
        else:
            vg = constrained.compiled_evaluate(grad_fun, mode, batched)
        xla = jax.jit(jax.vmap(cached_problem(box, tol, forward_config.replace(engine="xla"),
                                              key)))
        calls = [(merit, (u0j, starts)), (vg, (u0j, starts, lam, rho)), (xla, (u0j, starts))]
        if args.also_reverse:  # the reverse pass and the forward of its own engine
            rev_fun = cached_batch_problem(box, tol, derivative_config(config, "reverse"), key)
            calls += [(constrained.compiled_evaluate(rev_fun, "reverse", True),
                       (u0j, starts, lam, rho)), (jax.jit(rev_fun), (u0j, starts))]
        times, firsts = _call_times(calls)
        (t_fwd, t_vg, t_xla), (first_fwd, first_vg) = times[:3], firsts[:2]
        if args.also_reverse:
            reverse_timing = {"value_and_grad_call_s": times[3], "own_forward_call_s": times[4],
                              "value_and_grad_compile_s": firsts[3] - times[3],
                              "r_own_forward": times[3] / times[4],
                              "r_xla_forward": times[3] / t_xla,
                              "r_kernel_forward": times[3] / t_fwd}
            print("reverse", reverse_timing, flush=True)
        ratio = t_vg / t_fwd
        grad_evals = max(2, int(args.budget // ratio))
        print(f"[{time.perf_counter() - t_all:.0f} s] {n} starts, S = {rs.samples}: forward "
              f"{t_fwd:.3f} s ({forward_config.resolved_engine().value}; xla {t_xla:.3f} s), "
              f"value-and-grad ({mode}) {t_vg:.3f} s per call of all starts; r = {ratio:.2f} "
              f"({t_vg / t_xla:.2f} xla forwards); gradient budget {grad_evals} evaluations",
              flush=True)

    def score(u: np.ndarray) -> Any:
        design = box.apply(starts, jnp.asarray(u, dtype))
        return evaluate_robust(design, tol, config=config, cvar_alpha=rs.cvar_alpha,
                               weight=rs.weight, draws=draws)

    results: dict[str, Any] = {}
    dev = jax.devices()[0]
    path = Path(args.out) if args.out else (
        Path(__file__).parent / "results"
        / f"{dt.date.today().isoformat()}-{args.device or dev.platform}-refine.json")

    def write(final: bool = False) -> None:
        """Write the JSON (after every method, so a run cut short keeps what it measured)."""
        out = {
            "summary": _summary_of(results, ratio), "methods": results, "complete": final,
            "setup": {"starts": n, "samples": rs.samples, "budget_forwards": args.budget,
                      "gradient_evaluations": grad_evals, "t_max": args.t_max,
                      "names": list(box.names), "low": list(box.low), "high": list(box.high),
                      "penalty": PENALTY, "margin_offset": rs.margin_offset,
                      "source": args.source or "random valid points",
                      "lockstep": args.lockstep,
                      "forward_engine": forward_config.resolved_engine().value,
                      "xla_forward_call_s": t_xla if math.isfinite(t_xla) else None,
                      "derivatives": mode, "reverse_timing": reverse_timing or None,
                      "command": "python " + " ".join(sys.argv),
                      "load_average": {"start": load_start, "now": _load()},
                      # measured only where the gradient method runs (else None)
                      **{k: v if math.isfinite(v) else None for k, v in (
                          ("forward_call_s", t_fwd), ("value_and_grad_call_s", t_vg),
                          ("forward_compile_s", first_fwd - t_fwd),
                          ("value_and_grad_compile_s", first_vg - t_vg))}},
            "machine": {"platform": dev.platform,
                        "device_kind": getattr(dev, "device_kind", ""),
                        "host": platform.node(), "python": platform.python_version(),
                        "jax": jax.__version__},
            "wall_s": time.perf_counter() - t_all,
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=2))
        if final:
            print(json.dumps(out["summary"], indent=2))
            print(f"wrote {path}")

    start_score = score(u0)
    results["start"] = _summ(start_score.robust_cost, start_score.p_valid,
                             np.asarray(start_score.nominal.valid), 0.0, 0)

    def one_start(i: int) -> Any:
        return jax.tree.map(lambda x: x[i:i + 1], starts)

    # the baselines call the same jitted merit; each batch size compiles once (1 for
    # Nelder-Mead, the population for CMA-ES, N for random search)
    def merit_rows(points: np.ndarray, base_rows: Any) -> tuple[np.ndarray, ...]:
        """``(merit, robust_cost, violation of validity)`` of each point."""
        mv, fv, vv = jax.device_get(merit(jnp.asarray(points, dtype), base_rows))
        return np.asarray(mv, float), np.asarray(fv, float), np.asarray(vv, float)

    def rep(i: int, m: int) -> Any:
        return jax.tree.map(lambda x: jnp.repeat(x[i:i + 1], m, 0), starts)

    def warm(m: int) -> None:
        """Compile the forward of a batch of ``m`` points (outside the wall times: the
        kernel engine's JAX programs compile per batch size)."""
        merit_rows(np.repeat(u0[:1], m, 0), rep(0, m))

    if "gradient" in methods:
        bounds = dict(zip(box.names, zip(box.low, box.high, strict=True), strict=True))
        settings = rs.replace(solver=rs.solver.replace(max_evals=grad_evals))
        # compile apart, as warm() does for the baselines: a first, identical run compiles
        # the solver's own programs (its state updates and line search, whose static
        # settings include max_evals) and every batch size the differences take, which
        # would otherwise fall in the first evaluations' wall times (about 1.5 s)
        t0 = time.perf_counter()
        refine_robust(starts, box.names, bounds, config, tol, settings)
        gradient_warm_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        ref = refine_robust(starts, box.names, bounds, config, tol, settings)
        wall = time.perf_counter() - t0
        fr = ref.final_robust
        results["gradient"] = _summ(fr.robust_cost, fr.p_valid, np.asarray(fr.nominal.valid),
                                    wall, grad_evals)
        results["gradient"]["stop"] = ref.solver.stop_labels
        results["gradient"]["designs"] = _designs(ref.final, box)
        results["gradient"]["derivatives"] = mode
        results["gradient"]["warm_up_s"] = gradient_warm_s
        results["gradient"]["evaluations"] = ref.solver.evaluations.tolist()
        results["gradient"]["gradients"] = ref.solver.gradients.tolist()
        # a trial is one forward; an accepted one's gradient r - 1 more (value-only trials)
        results["gradient"]["forward_equivalents_used"] = float(np.median(
            ref.solver.evaluations + ref.solver.gradients * (ratio - 1.0)))
        hist = ref.solver.history
        best = np.where(np.isfinite(hist["best_f"]), hist["best_f"], np.inf)
        results["gradient"]["trace"] = {"wall_s": hist["wall_s"].tolist(),
                                        "median_best_robust_cost":
                                            np.median(best, axis=1).tolist()}
        results["gradient"]["source"] = ref.source.tolist()
        if args.table:
            Path(args.table).mkdir(parents=True, exist_ok=True)
            robust_refinement_table(ref).to_parquet(Path(args.table) / "refine.parquet")
        print("gradient", {k: v for k, v in results["gradient"].items()
                           if not isinstance(v, list)}, flush=True)
        write()

    def finish(name: str, best_u: np.ndarray, wall: float) -> None:
        sc = score(best_u)
        results[name] = _summ(sc.robust_cost, sc.p_valid, np.asarray(sc.nominal.valid), wall,
                              args.budget)
        results[name]["designs"] = _designs(box.apply(starts, jnp.asarray(best_u, dtype)), box)
        print(name, {k: v for k, v in results[name].items() if not isinstance(v, list)},
              flush=True)
        write()

    if "nelder_mead" in methods:
        from scipy.optimize import minimize

        warm(n if args.lockstep else 1)
        t0 = time.perf_counter()
        seen_nm: list[list] = [[] for _ in range(n)]

        def run_nm(i: int, evaluate: Callable[[np.ndarray], tuple]) -> None:
            def fn(x: np.ndarray) -> float:
                m, f, v = evaluate(x)
                seen_nm[i].append((m, f, v, np.clip(x, 0, 1)))
                return m

            minimize(fn, u0[i], method="Nelder-Mead", bounds=[(0.0, 1.0)] * box.size,
                     options={"maxfev": args.budget, "xatol": 1e-6, "fatol": 1e-9})

        if args.lockstep:
            def batch_nm(requests: dict[int, np.ndarray]) -> dict[int, tuple]:
                pts = u0.copy()
                for i, x in requests.items():
                    pts[i] = x
                m, f, v = merit_rows(pts, starts)
                return {i: (float(m[i]), float(f[i]), float(v[i])) for i in requests}

            _lockstep(run_nm, n, batch_nm)
        else:
            for i in range(n):
                base = rep(i, 1)

                def single(x: np.ndarray, base: Any = base) -> tuple:
                    m, f, v = merit_rows(x[None], base)
                    return float(m[0]), float(f[0]), float(v[0])

                run_nm(i, single)
        finish("nelder_mead", np.stack([_pick(s) for s in seen_nm]), time.perf_counter() - t0)

    if "cma" in methods:
        import cma

        t0 = time.perf_counter()

        def gaussian(seed: int) -> Callable[..., np.ndarray]:
            """Each strategy's own normal stream (pycma's ``seed`` reseeds NumPy's global one,
            which strategies run side by side would share)."""
            rng = np.random.default_rng(seed)
            return lambda *shape: rng.standard_normal(shape)

        strategies = [cma.CMAEvolutionStrategy(u0[i], 0.1, {"bounds": [0.0, 1.0],
                                                            "randn": gaussian(1 + i),
                                                            "verbose": -9,
                                                            "maxfevals": args.budget})
                      for i in range(n)]
        pop = strategies[0].popsize
        warm(pop * n if args.lockstep else pop)
        t0 = time.perf_counter()  # the strategies' set-up counted, the compilation not
        seen_cma: list[list] = [[] for _ in range(n)]
        cma_used = [0] * n

        def running(i: int) -> bool:
            return not strategies[i].stop() and cma_used[i] + pop <= args.budget

        def tell(i: int, pts: np.ndarray, m: np.ndarray, f: np.ndarray, v: np.ndarray) -> None:
            cma_used[i] += len(pts)
            seen_cma[i].extend(zip(m, f, v, pts, strict=True))
            strategies[i].tell(list(pts), list(m))

        if args.lockstep:  # one call per generation of all running strategies
            pop_base = jax.tree.map(lambda x: jnp.repeat(x, pop, 0), starts)
            while active := [i for i in range(n) if running(i)]:
                pts = np.repeat(u0, pop, 0)
                asked = {i: np.asarray(strategies[i].ask()) for i in active}
                for i, p in asked.items():
                    pts[i * pop:(i + 1) * pop] = p
                m, f, v = merit_rows(pts, pop_base)
                for i, p in asked.items():
                    rows = slice(i * pop, (i + 1) * pop)
                    tell(i, p, m[rows], f[rows], v[rows])
        else:  # one start after another, its population in one call
            for i in range(n):
                pop_base = rep(i, pop)
                while running(i):
                    p = np.asarray(strategies[i].ask())
                    tell(i, p, *merit_rows(p, pop_base))
        finish("cma", np.stack([_pick(s) for s in seen_cma]), time.perf_counter() - t0)
        results["cma"]["forward_equivalents_used"] = float(np.median(cma_used))

    if "random" in methods:
        warm(n)
        t0 = time.perf_counter()
        rng = np.random.default_rng(args.seed + 7)
        best_u = u0.copy()
        pts = rng.uniform(size=(n, args.budget - 1, box.size))
        pts = np.concatenate([u0[:, None], pts], axis=1)
        seen_all: list[list] = [[] for _ in range(n)]
        for k in range(args.budget):  # one batched call of all N starts per sample
            m, f, v = merit_rows(pts[:, k], starts)
            for i in range(n):
                seen_all[i].append((m[i], f[i], v[i], pts[i, k]))
        for i in range(n):
            best_u[i] = _pick(seen_all[i])
        finish("random", best_u, time.perf_counter() - t0)

    write(final=True)


def _load() -> str:
    """The machine's load average (``/proc/loadavg``), for beside the timings."""
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


def _time_to(trace: dict[str, list[float]] | None, target: float | None) -> float | None:
    """First wall time [s] of the solver at which the median over the starts of the best
    valid robust cost so far is at most ``target`` (None: never, or nothing to compare)."""
    if not trace or target is None:
        return None
    for wall, cost in zip(trace["wall_s"], trace["median_best_robust_cost"], strict=True):
        if cost <= target:
            return float(wall)
    return None


def _summary_of(results: dict[str, Any], ratio: float) -> dict[str, Any]:
    baselines = {k: v for k, v in results.items() if k in ("nelder_mead", "cma", "random")}
    best_name = min(baselines, key=lambda k: baselines[k]["median_robust_cost"]) \
        if baselines else None
    g = results.get("gradient")
    target = baselines[best_name]["median_robust_cost"] if best_name else None
    reach = _time_to(g.get("trace") if g else None, target)
    return {
        "gradient_time_to_best_baseline_cost_s": reach,
        "gradient_time_to_best_baseline_cost_in_baseline_walls":
            reach / baselines[best_name]["wall_s"] if reach is not None else None,
        "gradient_median_robust_cost": g["median_robust_cost"] if g else None,
        "best_baseline": best_name,
        "best_baseline_median_robust_cost":
            baselines[best_name]["median_robust_cost"] if best_name else None,
        "gradient_wall_s": g["wall_s"] if g else None,
        "best_baseline_wall_s": baselines[best_name]["wall_s"] if best_name else None,
        "min_p_valid": g["min_p_valid"] if g else None,
        "gradient_forward_equivalents_used": g.get("forward_equivalents_used") if g else None,
        "value_and_grad_in_forwards": ratio if math.isfinite(ratio) else None,
        "derivatives": results.get("gradient", {}).get("derivatives"),
    }


def _lockstep(run_one: Callable[[int, Callable[[np.ndarray], Any]], None], n: int,
              evaluate: Callable[[dict[int, np.ndarray]], dict[int, Any]]) -> None:
    """Run ``n`` sequential optimisers side by side, merging their evaluations.

    ``run_one(i, fn)`` runs start ``i`` (one thread each), calling ``fn(x)`` for every
    evaluation; whenever every running start waits on ``fn``, ``evaluate({i: x})`` computes
    all of their requests in one batched call. Each start sees exactly the values it would
    get alone. An optimiser's exception is raised here after all threads end.
    """
    cond = threading.Condition()
    pending: dict[int, np.ndarray] = {}
    answers: dict[int, Any] = {}
    running = set(range(n))
    errors: list[BaseException] = []

    def fn_of(i: int) -> Callable[[np.ndarray], Any]:
        def fn(x: np.ndarray) -> Any:
            with cond:
                pending[i] = np.asarray(x, float).copy()
                cond.notify_all()
                cond.wait_for(lambda: i in answers)
                return answers.pop(i)
        return fn

    def worker(i: int) -> None:
        try:
            run_one(i, fn_of(i))
        except BaseException as e:  # noqa: BLE001 - re-raised in the caller's thread
            errors.append(e)
        finally:
            with cond:
                running.discard(i)
                cond.notify_all()

    threads = [threading.Thread(target=worker, args=(i,), daemon=True) for i in range(n)]
    for t in threads:
        t.start()
    while True:
        with cond:
            cond.wait_for(lambda: len(pending) >= len(running))
            if not running:
                break
            requests = dict(pending)
            pending.clear()
        out = evaluate(requests)  # an error here ends the run (the threads are daemons)
        with cond:
            answers.update(out)
            cond.notify_all()
    for t in threads:
        t.join()
    if errors:
        raise errors[0]


def _designs(design: Any, box: Any) -> dict[str, list[float]]:
    """The free parameters of the returned designs, per start (for a 3D check)."""
    return {name: np.asarray(design.get(name), float).tolist() for name in box.names}


def _pick(seen: list) -> np.ndarray:
    """Of ``(merit, robust_cost, violation of validity, u)`` records: the lowest robust cost
    among the valid points (violation 0), else the lowest merit."""
    valid = [s for s in seen if s[2] <= 0.0 and math.isfinite(s[1])]
    if valid:
        return np.asarray(min(valid, key=lambda s: s[1])[3], float)
    pool = [s for s in seen if math.isfinite(s[0])] or seen
    return np.asarray(min(pool, key=lambda s: s[0])[3], float)


if __name__ == "__main__":
    main()
