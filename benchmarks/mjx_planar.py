"""Designs per second: MJX on the planar chain against the JAX model, same designs.

For each batch size B and precision, the same B designs (random perturbations of the
paper's design; of ``2 B`` drawn, the first ``B`` with a release pose) are simulated

* by the JAX model: ``simulate(design, Config(precision=p))`` (its early-exit loop stops
  when every design of the batch has ended);
* by MJX: one jitted, vmapped ``lax.scan`` of ``mjx.step`` with the same controller, for
  as many steps as the JAX model's longest step took (so both cover every design's step).

Compile time (first call) and the median run time of ``--repeats`` further calls are
measured with ``block_until_ready``; designs/s = B / run time. Host-side model building
for MJX (one MJCF compile and ``put_model`` per design) is reported separately.

Usage::

    python benchmarks/mjx_planar.py --batch 16,64,256 --precision f32,f64 --out mjx.json

Prints a table and writes JSON (device, versions, one row per engine x precision x B).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from typing import Any

import jax
import numpy as np


def _device() -> dict[str, Any]:
    import importlib.metadata as md

    dev = jax.devices()[0]
    versions = {pkg: md.version(pkg) for pkg in ("jax", "jaxlib", "mujoco", "mujoco-mjx")}
    return {"platform": dev.platform, "device_kind": getattr(dev, "device_kind", ""),
            "versions": versions}


def _timed(fn: Any, repeats: int) -> tuple[float, float]:
    start = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - start
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - start)
    return first, statistics.median(runs)


def bench(batch: int, precision: str, repeats: int, seed: int) -> list[dict[str, Any]]:
    from strider_jax import Config, simulate
    from strider_jax.crosscheck._common import mjx_precision
    from strider_jax.crosscheck.designs import perturbed_designs
    from strider_jax.crosscheck.planar import prepare_mjx_planar, start_angles

    # draw more than needed and keep the first ``batch`` designs that have a release pose
    drawn = perturbed_designs(2 * batch, seed=seed)
    _, feasible = start_angles(drawn)
    keep = np.flatnonzero(np.asarray(feasible))[:batch]
    if len(keep) < batch:
        raise SystemExit(f"seed {seed}: only {len(keep)} of {2 * batch} drawn designs have a "
                         "release pose; pick another --seed")
    design = jax.tree.map(lambda x: x[keep], drawn)
    q0, _ = start_angles(design)
    config = Config(contact="lenient", precision=precision)
    first, run = _timed(lambda: simulate(design, config).result.step_time, repeats)
    step_time = simulate(design, config).result.step_time
    n_steps = int(np.ceil(float(np.max(step_time)) / config.dt)) + 1
    rows = [{"engine": "jax", "precision": precision, "batch": batch, "steps": n_steps,
             "compile_s": first - run, "run_s": run, "prepare_s": 0.0,
             "designs_per_s": batch / run}]
    with mjx_precision(config.precision) as dtype:
        start = time.perf_counter()
        prepared = prepare_mjx_planar(design, config, dtype, q0)
        prepare = time.perf_counter() - start
        first, run = _timed(lambda: prepared.run(n_steps), repeats)
    rows.append({"engine": "mjx", "precision": precision, "batch": batch, "steps": n_steps,
                 "compile_s": first - run, "run_s": run, "prepare_s": prepare,
                 "designs_per_s": batch / run})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", default="16,64", help="comma list of batch sizes")
    parser.add_argument("--precision", default="f32,f64", help="comma list of f32, f64")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="mjx_planar.json", help="JSON output path")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    rows = []
    for precision in args.precision.split(","):
        for batch in (int(b) for b in args.batch.split(",")):
            rows.extend(bench(batch, precision.strip(), args.repeats, args.seed))
            for row in rows[-2:]:
                print(f"{row['engine']:>4} {row['precision']} B={row['batch']:>6} "
                      f"steps={row['steps']} compile={row['compile_s']:8.2f}s "
                      f"prepare={row['prepare_s']:6.2f}s run={row['run_s']:8.4f}s "
                      f"designs/s={row['designs_per_s']:10.1f}", flush=True)
    out = {"benchmark": "mjx_planar", "device": _device(), "rows": rows}
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=2)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
