"""The kernel engine against the XLA engine over the whole allowed parameter range, fp64,
with each disagreement set beside the XLA engine's own sensitivity (docs/model.md,
*Numerical checks*).

The tests hold the two engines to 1e-9 relative with the same failure codes on
well-conditioned sets (``tests/test_kernel.py``). Here designs are drawn over every
parameter's allowed range and the release pose (:func:`full_range`, the sampler of the
review of 2026-12-25); for each design beyond the tolerance, the XLA engine runs it again
with ``l1`` changed by one part in 1e13, and the design counts as *within its conditioning*
where that change moves its failure code, or moves the XLA engine's columns at least a
tenth as far as the two engines differ, in the worst column beyond the tolerance or over
all columns (each change relative to ``ATOL + |value|``, a change of more than 100 %
counted as 100 %: order one is order one): rounding alone then decides such a step. A
design outside its conditioning would be a defect of one engine.

Usage (from the repository root)::

    python -m benchmarks.agreement_conditioning --contact liftoff,lenient --n 1000 --t-max 2.5

Writes ``benchmarks/results/<date>-cpu-agreement-conditioning.json``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
RTOL, ATOL = 1e-9, 1e-12
PERTURBATION = 1e-13
WITHIN = 0.1
"""A disagreement is within the design's conditioning where the XLA engine's own change
under the perturbation is at least this fraction of the gap."""

_DEFAULTS = {"l1": 1.87, "l2": 0.187, "l3": 0.5, "l4": 1.3,
             "m1": 2.05, "m2": 5.0, "m3": 0.75, "m4": 1.3}


def full_range(n: int, seed: int) -> dict[str, np.ndarray]:
    """``n`` designs over the allowed range of every parameter: lengths and masses 0.1-5x
    and 0.05-20x the defaults for a quarter (0.5-2x and 0.3-3x for the rest), CGs anywhere
    on their links (both ends included), explicit inertias for some, the gains, limits
    (``inf`` for 40 %), release pose, gravity, weights and thresholds, with range edges."""
    r = np.random.default_rng(seed)

    def logu(lo: float, hi: float) -> np.ndarray:
        return np.exp(r.uniform(np.log(lo), np.log(hi), n))

    def edge(x: np.ndarray, lo: float, hi: float, p: float = 0.05) -> np.ndarray:
        u = r.random(n)
        return np.where(u < p, lo, np.where(u < 2 * p, hi, x))

    wide = r.random(n) < 0.25
    c: dict[str, np.ndarray] = {}
    for name in ("l1", "l2", "l3", "l4"):
        c[name] = _DEFAULTS[name] * np.where(wide, logu(0.1, 5.0), logu(0.5, 2.0))
    for name in ("l3", "l4"):
        c[name] = np.where(r.random(n) < 0.3, r.uniform(0.5, 1.5, n), c[name])
    for i in range(1, 5):
        c[f"c{i}"] = edge(r.uniform(0.0, 1.0, n), 0.0, 1.0) * c[f"l{i}"]
        c[f"m{i}"] = _DEFAULTS[f"m{i}"] * np.where(wide, logu(0.05, 20.0), logu(0.3, 3.0))
    c["inertia_scale"] = logu(0.05, 10.0)
    for i in range(1, 5):
        rod = c[f"m{i}"] * c[f"l{i}"] ** 2 / 12 * c["inertia_scale"]
        c[f"I{i}"] = np.where(r.random(n) < 0.15, logu(1e-4, 2.0), rod)
    c["k"] = edge(r.uniform(-20.0, 60.0, n), -50.0, 200.0, 0.02)
    c["kp"] = edge(logu(1.0, 2000.0), 0.0, 5000.0, 0.03)
    c["kd"] = edge(logu(0.01, 100.0), 0.0, 200.0, 0.03)
    phi0 = edge(r.uniform(-np.pi, np.pi, n), -np.pi, np.pi, 0.03)
    c["phi0"] = np.where(r.random(n) < 0.5, r.uniform(-0.5, 0.5, n), phi0)
    c["b_knee"] = np.where(r.random(n) < 0.3, 0.0, logu(1e-3, 20.0))
    for name in ("tau_max_rotator", "tau_max_flexure"):
        c[name] = np.where(r.random(n) < 0.4, np.inf, logu(1e-3, 500.0))
    shank = edge(r.uniform(-90.0, 90.0, n), -90.0, 90.0, 0.03)
    c["shank_angle0_deg"] = np.where(r.random(n) < 0.75, r.uniform(-20.0, 20.0, n), shank)
    c["cg_offset"] = np.where(r.random(n) < 0.85, r.uniform(-0.05, 0.1, n),
                              r.uniform(-0.5, 0.5, n))
    c["arm_height"] = logu(1e-5, 0.3)
    c["g"] = logu(0.5, 30.0)
    for j in range(1, 5):
        c[f"w{j}"] = np.where(r.random(n) < 0.1, 0.0, logu(1e-3, 100.0))
    c["mu"] = edge(logu(1e-3, 5.0), 0.0, 20.0, 0.05)
    c["min_clearance"] = np.where(r.random(n) < 0.1, 0.0, logu(1e-4, 0.3))
    c["max_end_lean_deg"] = edge(r.uniform(0.01, 90.0, n), 1e-9, 90.0, 0.05)
    return c


def _relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``|a - b| / (ATOL + |b|)``, 0 where equal (NaN alike), inf where one is not finite."""
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    gap = np.where(same, 0.0, np.abs(a - b))
    return np.nan_to_num(gap / (ATOL + np.abs(b)), nan=np.inf)


def compare(contact: str, n: int, t_max: float, seed: int) -> dict[str, Any]:
    """One contact mode: counts, the worst relative gap per column, and each disagreeing
    design's gap beside the XLA engine's own change under the perturbation."""
    from strider_jax import Config, design_from_columns
    from strider_jax.core.failure import Failure
    from strider_jax.core.names import METRIC_NAMES
    from strider_jax.core.params import check_values
    from strider_jax.engines.kernel.engine import simulate_kernel
    from strider_jax.physics.simulate import _simulate_jit

    cols = full_range(n, seed)
    check_values(cols)  # every design is in range: what simulate() would accept
    config = Config(contact=contact, t_max=t_max)

    def xla(columns: dict[str, np.ndarray], m: int) -> dict[str, np.ndarray]:
        design = design_from_columns(columns, m)
        return _simulate_jit(design, config.replace(engine="xla")).result.to_dict()

    t0 = time.perf_counter()
    ref = {k: np.asarray(v) for k, v in xla(cols, n).items()}
    t_xla = time.perf_counter() - t0
    t0 = time.perf_counter()
    got = {k: np.asarray(v) for k, v in
           simulate_kernel(design_from_columns(cols, n), config).to_dict().items()}
    t_kernel = time.perf_counter() - t0
    beyond = ref["failure"] != got["failure"]
    for name in METRIC_NAMES:
        a, b = got[name], ref[name]
        close = (a == b) | (np.isnan(a) & np.isnan(b)) | (np.abs(a - b) <= ATOL + RTOL * np.abs(b))
        beyond |= ~close
    designs = []
    for i in np.flatnonzero(beyond):
        gaps = {name: float(_relative(got[name][i:i + 1], ref[name][i:i + 1])[0])
                for name in METRIC_NAMES}
        out = [name for name in METRIC_NAMES  # the columns beyond the tolerance
               if not abs(got[name][i] - ref[name][i]) <= ATOL + RTOL * abs(ref[name][i])]
        worst = max(out or METRIC_NAMES, key=gaps.get)
        pair = {k: np.array([v[i], v[i]]) for k, v in cols.items()}
        pair["l1"] = pair["l1"] * np.array([1.0, 1.0 + PERTURBATION])
        moved = {k: np.asarray(v) for k, v in xla(pair, 2).items()}
        own = {name: float(_relative(moved[name][1:], moved[name][:1])[0])
               for name in METRIC_NAMES}
        codes_moved = bool(moved["failure"][0] != moved["failure"][1])
        within = (codes_moved or own[worst] >= WITHIN * gaps[worst]
                  or min(1.0, max(own.values())) >= WITHIN * min(1.0, max(gaps.values())))
        designs.append({
            "design": int(i), "worst_column": worst, "gap": gaps[worst],
            "max_gap": max(gaps.values()),
            "xla_failure": int(ref["failure"][i]), "kernel_failure": int(got["failure"][i]),
            "xla_own_change": own[worst], "xla_own_max_change": max(own.values()),
            "xla_own_failure_change": codes_moved, "within_conditioning": bool(within),
        })
    stepping = int(np.sum(ref["failure"] != int(Failure.INFEASIBLE_START)))
    return {
        "contact": contact, "n": n, "t_max": t_max, "seed": seed,
        "xla_s": t_xla, "kernel_s": t_kernel,
        "stepping_designs": stepping,
        "beyond_tolerance": int(beyond.sum()),
        "failure_codes_differ": int(np.sum(ref["failure"] != got["failure"])),
        "within_conditioning": sum(d["within_conditioning"] for d in designs),
        "outside_conditioning": [d for d in designs if not d["within_conditioning"]],
        "max_relative_gap": {name: float(_relative(got[name], ref[name]).max())
                             for name in METRIC_NAMES},
        "designs": designs,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--contact", default="liftoff,lenient")
    parser.add_argument("--n", type=int, default=1000)
    parser.add_argument("--t-max", type=float, default=2.5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = [compare(contact, args.n, args.t_max, args.seed)
            for contact in args.contact.split(",")]
    for row in rows:
        print(f"{row['contact']}: {row['n']} designs ({row['stepping_designs']} with a release "
              f"pose), t_max {row['t_max']} s: {row['beyond_tolerance']} beyond {RTOL:g} "
              f"({row['failure_codes_differ']} in their failure code), "
              f"{row['within_conditioning']} of them within their conditioning, "
              f"{len(row['outside_conditioning'])} outside; xla {row['xla_s']:.1f} s, "
              f"kernel {row['kernel_s']:.1f} s", flush=True)
    out = Path(args.out) if args.out else (
        RESULTS / f"{dt.date.today().isoformat()}-cpu-agreement-conditioning.json")
    out.write_text(json.dumps({"command": "python -m benchmarks.agreement_conditioning "
                               + " ".join(argv or []), "rtol": RTOL, "atol": ATOL,
                               "perturbation": PERTURBATION, "within": WITHIN,
                               "rows": rows}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
