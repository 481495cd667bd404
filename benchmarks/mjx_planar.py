"""Designs per second: MJX on the planar chain against the JAX model, same designs.

For each batch size B and precision, the same B designs (random perturbations of the
paper's design; of ``2 B`` drawn, the first ``B`` with a release pose) are simulated

* by the JAX model with each engine: ``simulate(design, Config(precision=p, engine=e))``
  (``xla``: the early-exit loop stops when every design of the batch has ended; ``fused``:
  lane refill);
* by MJX: one jitted, vmapped ``lax.scan`` of ``mjx.step`` with the same controller, for
  as many steps as the JAX model's longest step took (so both cover every design's step).

Compile time (first call) and the median run time of ``--repeats`` further calls are
measured with ``block_until_ready``; designs/s = B / run time. Host-side model building
for MJX (one MJCF compile and ``put_model`` per design, ~0.1 s each) is reported
separately; ``--distinct N`` prepares N models and tiles them up to B.

Usage::

    python benchmarks/mjx_planar.py --batch 16,64,256 --precision f32,f64 --out mjx.json

Prints a table and writes JSON (device, versions, one row per engine x precision x B).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import time
from typing import Any

import jax
import jax.numpy as jnp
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


def _tiled(prepared: Any, copies: int) -> Any:
    """``prepared`` (an ``MjxPlanarBatch``) repeated ``copies`` times along the batch: the
    same rollouts' work as ``copies * size`` distinct models without preparing each."""
    if copies == 1:
        return prepared
    groups = []
    for idx, model, axes, designs, qpos0 in prepared.groups:
        leaves, treedef = jax.tree.flatten(model)
        leaves = [jnp.concatenate([x] * copies) if ax == 0 else x
                  for x, ax in zip(leaves, axes, strict=True)]
        idx = np.concatenate([idx + k * prepared.size for k in range(copies)])
        designs = jax.tree.map(lambda x: jnp.concatenate([x] * copies), designs)
        groups.append((idx, jax.tree.unflatten(treedef, leaves), axes, designs,
                       jnp.concatenate([qpos0] * copies)))
    return dataclasses.replace(prepared, size=prepared.size * copies, groups=tuple(groups))


def bench(batch: int, precision: str, repeats: int, seed: int,
          distinct: int | None = None) -> list[dict[str, Any]]:
    """JAX (both engines) and MJX rollouts of ``batch`` designs of the same chain.

    MJX prepares one model per design on the host (~0.1 s each); with ``distinct`` it
    prepares that many and tiles them up to ``batch`` (the rollouts cost the same).
    """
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
    rows = []
    n_steps = 0
    for engine in ("xla", "fused"):
        config = Config(contact="lenient", precision=precision, engine=engine)
        first, run = _timed(lambda c=config: simulate(design, c).result.step_time, repeats)
        step_time = simulate(design, config).result.step_time
        n_steps = max(n_steps, int(np.ceil(float(np.max(step_time)) / config.dt)) + 1)
        rows.append({"engine": f"jax-{engine}", "precision": precision, "batch": batch,
                     "steps": n_steps, "compile_s": first - run, "run_s": run,
                     "prepare_s": 0.0, "designs_per_s": batch / run})
    copies = 1
    if distinct and distinct < batch:
        copies = -(-batch // distinct)
        distinct = batch // copies
    sub = design if copies == 1 else jax.tree.map(lambda x: x[:distinct], design)
    with mjx_precision(config.precision) as dtype:
        start = time.perf_counter()
        prepared = _tiled(prepare_mjx_planar(sub, config, dtype, q0[:len(sub.k)]), copies)
        prepare = time.perf_counter() - start
        first, run = _timed(lambda: prepared.run(n_steps), repeats)
    rows.append({"engine": "mjx", "precision": precision, "batch": prepared.size,
                 "distinct_models": prepared.size // copies, "steps": n_steps,
                 "compile_s": first - run, "run_s": run, "prepare_s": prepare,
                 "designs_per_s": prepared.size / run})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", default="16,64", help="comma list of batch sizes")
    parser.add_argument("--precision", default="f32,f64", help="comma list of f32, f64")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--distinct", type=int, default=None,
                        help="distinct MJX models, tiled up to each batch")
    parser.add_argument("--out", default="mjx_planar.json", help="JSON output path")
    args = parser.parse_args()
    jax.config.update("jax_enable_x64", True)
    rows = []
    for precision in args.precision.split(","):
        for batch in (int(b) for b in args.batch.split(",")):
            rows.extend(bench(batch, precision.strip(), args.repeats, args.seed, args.distinct))
            for row in rows[-3:]:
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
