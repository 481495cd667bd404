"""JAX gradient refinement against SciPy baselines on the scalar reference, same 64 starts.

Baselines (per start, one after another, as a user of the reference model would run them):

* SciPy Nelder-Mead with bounds on ``strider_jax.reference.simulate_reference``;
* SciPy L-BFGS-B with two-point finite-difference gradients (``eps`` in normalised
  coordinates) on the same function.

Both optimise the Table 1 cost (failure = penalty 100) over ``l3, l4, c4, k`` in the default
box (:func:`strider_jax.refine.make_box`), in the same normalised coordinates as the JAX
refinement. The reference runs its fixed-step RK4 (dt = 1e-3, continuous control), the
discretisation of the JAX model, so costs are comparable across methods; every final
design is also re-evaluated by the other model.

The starts: uniform random points of the box (seeded) whose step is ok, the first N.

Usage::

    python benchmarks/refine_baselines.py --part starts --out bench.json
    python benchmarks/refine_baselines.py --part jax --out bench.json      # (GPU or CPU)
    python benchmarks/refine_baselines.py --part scipy --out bench.json [--workers 2]
    python benchmarks/refine_baselines.py --part report --out bench.json

``--part all`` does everything in one process. Parts read and update the same JSON file.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

NAMES = ("l3", "l4", "c4", "k")
PENALTY = 100.0


def _box():
    from strider_jax.refine import make_box

    return make_box(NAMES)


def _theta(u: np.ndarray) -> np.ndarray:
    box = _box()
    return np.asarray(box.low) + np.asarray(u) * box.width()


def make_starts(n: int, seed: int) -> np.ndarray:
    """``n`` uniform random points of the box (normalised) whose step is ok in JAX."""
    import jax.numpy as jnp

    from strider_jax import Config, make_design, simulate

    box = _box()
    rng = np.random.default_rng(seed)
    found: list[np.ndarray] = []
    while len(found) < n:
        u = rng.uniform(size=(512, len(NAMES)))
        theta = _theta(u)
        u = u[theta[:, 2] <= theta[:, 1]]  # c4 <= l4
        design = box.apply(jax_stack(make_design(), len(u)), jnp.asarray(u))
        ok = np.asarray(simulate(design, Config(contact="lenient")).result.failure) == 0
        found.extend(u[ok])
    return np.asarray(found[:n])


def jax_stack(design: Any, n: int) -> Any:
    import jax
    import jax.numpy as jnp

    return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), design)


def run_jax(u0: np.ndarray, optimizer: str, steps: int, warm: bool = True) -> dict[str, Any]:
    """Refine every start at once; wall times with (cold) and without (warm) compilation."""
    import jax
    import jax.numpy as jnp

    from strider_jax import Config, make_design
    from strider_jax.refine import Objective, RefineSettings, minimize

    box = _box()
    n = len(u0)
    base = jax_stack(make_design(), n)
    settings = RefineSettings(optimizer=optimizer, steps=steps)
    lenient = Config(contact="lenient")  # the recorded baselines are of the paper's model
    cold = minimize(base, Objective.cost(), box, jnp.asarray(u0), lenient, settings)
    warm_run = cold
    if warm:
        warm_run = minimize(base, Objective.cost(), box, jnp.asarray(u0), lenient, settings)
        assert np.allclose(cold.u, warm_run.u)
    return {
        "method": f"jax_{optimizer}",
        "indices": list(range(n)),
        "device": str(jax.devices()[0].device_kind),
        "platform": jax.default_backend(),
        "u": warm_run.u.tolist(),
        "cost": np.asarray(warm_run.result.cost, float).tolist(),
        "failure": np.asarray(warm_run.result.failure, int).tolist(),
        "evaluations": (warm_run.iterations + 2).tolist(),  # start + steps + final
        "wall_s": warm_run.wall_s,
        "wall_cold_s": cold.wall_s,
        "warm": warm,
    }


def _reference_cost(u: np.ndarray) -> float:
    from strider_jax.reference import simulate_reference

    if np.any(u < 0.0) or np.any(u > 1.0):
        return PENALTY
    theta = _theta(u)
    params = dict(zip(NAMES, (float(x) for x in theta), strict=True))
    if params["c4"] > params["l4"]:
        return PENALTY
    result = simulate_reference(params, integrator="rk4", dt=1e-3)
    return float(result.metrics["cost"])


def _scipy_one(args: tuple[int, np.ndarray, str, int]) -> dict[str, Any]:
    from scipy.optimize import minimize as sp_minimize

    index, u0, method, budget = args
    count = [0]

    def f(u: np.ndarray) -> float:
        count[0] += 1
        return _reference_cost(np.clip(u, 0.0, 1.0))

    t0 = time.perf_counter()
    bounds = [(0.0, 1.0)] * len(NAMES)
    if method == "nelder-mead":
        res = sp_minimize(f, u0, method="Nelder-Mead", bounds=bounds,
                          options={"maxfev": budget, "xatol": 1e-6, "fatol": 1e-8,
                                   "initial_simplex": _simplex(u0)})
    else:
        res = sp_minimize(f, u0, method="L-BFGS-B", bounds=bounds,
                          options={"maxfun": budget, "eps": 1e-6, "ftol": 1e-12, "gtol": 1e-8})
    u = np.clip(res.x, 0.0, 1.0)
    return {"index": index, "u": u.tolist(), "cost": _reference_cost(u), "nfev": count[0] + 1,
            "wall_s": time.perf_counter() - t0}


def _simplex(u0: np.ndarray) -> np.ndarray:
    """Initial simplex: 5 % of the box along each axis, inward at the upper bound."""
    pts = [u0]
    for j in range(len(u0)):
        p = u0.copy()
        p[j] = p[j] + 0.05 if p[j] <= 0.95 else p[j] - 0.05
        pts.append(p)
    return np.asarray(pts)


def run_scipy(u0: np.ndarray, method: str, budget: int, workers: int,
              subset: int | None = None) -> dict[str, Any]:
    """One SciPy run per start (the first ``subset`` starts if given)."""
    n = len(u0) if subset is None else min(subset, len(u0))
    jobs = [(i, u0[i], method, budget) for i in range(n)]
    t0 = time.perf_counter()
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            out = list(pool.map(_scipy_one, jobs))
    else:
        out = []
        for job in jobs:
            out.append(_scipy_one(job))
            done = len(out)
            print(f"  {method}: {done}/{len(jobs)} starts, cost {out[-1]['cost']:.5g}, "
                  f"{out[-1]['nfev']} evaluations, {time.perf_counter() - t0:.0f} s", flush=True)
    out.sort(key=lambda r: r["index"])
    return {
        "method": f"scipy_{method}",
        "device": platform.processor() or platform.machine(),
        "platform": "cpu (1 process)" if workers <= 1 else f"cpu ({workers} processes)",
        "indices": [r["index"] for r in out],
        "u": [r["u"] for r in out],
        "cost": [r["cost"] for r in out],
        "evaluations": [r["nfev"] for r in out],
        "wall_s": time.perf_counter() - t0,
        "wall_64_s": (time.perf_counter() - t0) * len(u0) / n,
        "wall_per_start_s": [r["wall_s"] for r in out],
        "budget": budget,
    }


def cross_costs(data: dict[str, Any]) -> None:
    """Re-evaluate every method's finals with the other model (reference and JAX)."""
    import jax.numpy as jnp

    from strider_jax import Config, make_design, simulate

    box = _box()
    for res in data["methods"].values():
        u = np.asarray(res["u"])
        if "cost_reference" not in res:
            res["cost_reference"] = [_reference_cost(x) for x in u]
        theta = _theta(u)
        valid = theta[:, 2] <= theta[:, 1]  # c4 <= l4, else the design is refused
        cost = np.full(len(u), PENALTY)
        design = box.apply(jax_stack(make_design(), int(valid.sum())), jnp.asarray(u[valid]))
        cost[valid] = np.asarray(simulate(design, Config(contact="lenient")).result.cost, float)
        res["cost_jax"] = cost.tolist()


def report(data: dict[str, Any]) -> str:
    """A side-by-side table; costs re-evaluated by the reference, on the common starts."""
    start_cost = np.asarray(data["start_cost"])
    methods = data["methods"]
    common = sorted(set.intersection(*(set(m["indices"]) for m in methods.values())))
    lines = [f"{len(start_cost)} starts (start cost median {np.median(start_cost):.4g}); "
             f"compared on the {len(common)} starts every method ran",
             f"{'method':>20s} {'device':>26s} {'median J':>9s} {'mean J':>8s} {'min J':>8s} "
             f"{'#best':>6s} {'#fail':>5s} {'evals':>7s} {'wall s':>9s} {'wall s/64':>10s}"]
    costs = {}
    for key, res in methods.items():
        c = np.asarray(res.get("cost_reference", res["cost"]))
        pos = {i: k for k, i in enumerate(res["indices"])}
        costs[key] = np.array([c[pos[i]] for i in common])
    for key, res in methods.items():
        c = costs[key]
        others = [costs[k] for k in methods if k != key]
        best = int(np.sum(np.all([c <= o + 1e-9 for o in others], axis=0))) if others else 0
        per_64 = res.get("wall_64_s", res["wall_s"])
        lines.append(f"{key:>20s} {res['device'][:26]:>26s} {np.median(c):9.4g} "
                     f"{np.mean(c):8.4g} {np.min(c):8.4g} {best:6d} {int(np.sum(c == PENALTY)):5d} "
                     f"{np.mean(res['evaluations']):7.1f} {res['wall_s']:9.1f} {per_64:10.1f}")
    lines.append("J: final cost re-evaluated by the scalar reference (rk4, dt = 1e-3); #best: "
                 "common starts where the method's final cost is <= every other's; #fail: final "
                 "design fails (cost = penalty 100; an ok design can cost more); wall s/64: "
                 "the wall time scaled to all 64 starts (SciPy runs one start after another)")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--part", choices=("starts", "jax", "scipy", "report", "all"),
                        default="all")
    parser.add_argument("--out", default="refine_baselines.json")
    parser.add_argument("--starts", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=100, help="JAX evaluations per start")
    parser.add_argument("--budget", type=int, default=200,
                        help="SciPy function evaluations per start")
    parser.add_argument("--methods", default="nelder-mead,l-bfgs-b")
    parser.add_argument("--optimizers", default="lbfgs,adam")
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--no-warm", action="store_true",
                        help="JAX: one run only (its wall time includes compilation)")
    parser.add_argument("--subset", type=int, default=None,
                        help="SciPy: only the first N starts (the reference is slow)")
    args = parser.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    path = Path(args.out)
    data: dict[str, Any] = json.loads(path.read_text()) if path.is_file() else {}
    data.setdefault("methods", {})

    def save() -> None:
        path.write_text(json.dumps(data, indent=1))

    if args.part in ("starts", "all") or "u0" not in data:
        u0 = make_starts(args.starts, args.seed)
        data["u0"] = u0.tolist()
        data["theta0"] = _theta(u0).tolist()
        data["start_cost"] = [_reference_cost(u) for u in u0]
        save()
        print(f"{len(u0)} starts, reference start cost median {np.median(data['start_cost']):.4g}")
    u0 = np.asarray(data["u0"])
    if args.part in ("jax", "all"):
        for opt in args.optimizers.split(","):
            res = run_jax(u0, opt, args.steps, warm=not args.no_warm)
            data["methods"][res["method"]] = res
            save()
            print(f"{res['method']} on {res['device']}: {res['wall_s']:.1f} s warm, "
                  f"{res['wall_cold_s']:.1f} s with compilation")
    if args.part in ("scipy", "all"):
        for method in args.methods.split(","):
            res = run_scipy(u0, method, args.budget, args.workers, args.subset)
            data["methods"][res["method"]] = res
            save()
            print(f"{res['method']}: {res['wall_s']:.1f} s")
    if args.part in ("report", "all"):
        cross_costs(data)
        data["host"] = {"cpu_count": os.cpu_count(), "machine": platform.machine()}
        save()
        print(report(data))


if __name__ == "__main__":
    main()
