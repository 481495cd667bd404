"""One benchmark harness: the scalar reference, JAX on CPU/GPU (f32, f64), reverse-mode
gradients and MJX, on the same designs, in one run on one machine.

Usage (from the repository root)::

    python -m benchmarks.run                       # every case that this machine can run
    python -m benchmarks.run --cases reference,jax,grad --sizes 1,100,1000
    python -m benchmarks.run --cases jax --precision f32,f64 --sizes 1000,100000,1000000

Designs: uniform in the paper's box (l3, l4 in [0.5, 1.5] m, c4 in [0, min(0.75, l4)] m,
k in [1, 10] N m/rad), seed 0, dt = 1 ms, t_max = 2.5 s, each batch run until every design
has ended. Compile time is measured apart (``lower().compile()``); run times are the median
of ``--repeat`` runs after one warm-up. Results go to
``benchmarks/results/<date>-<device>.json`` with a top-level ``summary``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
BOX = {"l3": (0.5, 1.5), "l4": (0.5, 1.5), "c4": (0.0, 0.75), "k": (1.0, 10.0)}

# Peak rates used for the roofline, per card: (fp32 FLOP/s, fp64 FLOP/s, bytes/s), from the
# vendors' datasheets (non-tensor-core FMA rates; HBM bandwidth).
PEAKS = {
    "H100": (66.9e12, 33.5e12, 3.35e12),
    "H200": (66.9e12, 33.5e12, 4.8e12),
}


def paper_box(n: int, seed: int = 0) -> dict[str, np.ndarray]:
    """``n`` designs uniform in the paper's box with ``c4 <= l4``."""
    rng = np.random.default_rng(seed)
    cols = {name: rng.uniform(lo, hi, n) for name, (lo, hi) in BOX.items()}
    cols["c4"] = rng.uniform(0.0, 1.0, n) * np.minimum(0.75, cols["l4"])
    return cols


def _median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_reference(n: int) -> dict[str, Any]:
    """The SciPy reference (DOP853, rtol = atol = 1e-10), one design at a time."""
    from strider_jax.reference import simulate_reference

    cols = paper_box(n)
    simulate_reference({})  # sympy derivation, once
    t0 = time.perf_counter()
    failures = [simulate_reference({k: float(v[i]) for k, v in cols.items()}).failure
                for i in range(n)]
    wall = time.perf_counter() - t0
    return {"case": "reference", "batch": n, "precision": "f64", "wall_s": wall,
            "designs_per_s": n / wall, "ok": failures.count("ok")}


def _cost_analysis(compiled: Any) -> dict[str, float]:
    cost = compiled.cost_analysis()
    if isinstance(cost, list):
        cost = cost[0] if cost else {}
    return {k: float(v) for k, v in (cost or {}).items() if k in ("flops", "bytes accessed")}


def step_work(precision: str, batch: int = 1024) -> dict[str, float]:
    """FLOPs and bytes of one vmapped RK4 step per design, from XLA's cost analysis
    (a while loop's body is counted once by XLA, so the step is analysed on its own)."""
    import jax

    from strider_jax import Config, design_from_columns
    from strider_jax.integrate import _step, initial_state
    from strider_jax.model import chain_constants

    config = Config(contact="lenient", precision=precision)
    design = design_from_columns(paper_box(batch), batch, dtype=config.dtype)

    def one(d):
        consts = chain_constants(d)
        return _step(d, consts, initial_state(d, consts, config), config)

    def step_only(d, s):
        return _step(d, chain_constants(d), s, config)

    states = jax.jit(jax.vmap(one))(design)
    compiled = jax.jit(jax.vmap(step_only)).lower(design, states).compile()
    work = _cost_analysis(compiled)
    return {key: value / batch for key, value in work.items()}


def bench_jax(n: int, precision: str, repeat: int, contact: str = "lenient") -> dict[str, Any]:
    """Forward simulation of ``n`` designs on the default JAX device, in ``contact`` mode."""
    import jax

    from strider_jax import Config, design_from_columns
    from strider_jax.simulate import _simulate_jit

    config = Config(precision=precision, contact=contact)
    design = design_from_columns(paper_box(n), n, dtype=config.dtype)
    design = jax.device_put(design)
    t0 = time.perf_counter()
    compiled = _simulate_jit.lower(design, config).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(design)
    jax.block_until_ready(out)
    run_s = _median_time(lambda: jax.block_until_ready(compiled(design)), repeat)
    result = out.result
    steps = int(np.max(np.asarray(result.step_time)) / config.dt + 0.5)
    blocks = -(-steps // config.block_size)
    row = {"case": "jax", "batch": n, "precision": precision, "contact": contact,
           "compile_s": compile_s,
           "run_s": run_s, "designs_per_s": n / run_s,
           "steps_executed": blocks * config.block_size,
           "ok": int(np.sum(np.asarray(result.failure) == 0)),
           "device": jax.devices()[0].device_kind}
    row.update(_memory(n))
    return row


def _memory(n: int) -> dict[str, Any]:
    import jax

    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    return {"peak_bytes": peak, "bytes_per_design": None if peak is None else peak / n}


def bench_grad(n: int, precision: str, repeat: int) -> dict[str, Any]:
    """Reverse-mode gradient of the cost w.r.t. (l3, l4, c4, k), vmapped over designs."""
    import jax
    import jax.numpy as jnp

    from strider_jax import Config, design_from_columns
    from strider_jax.simulate import simulate_step

    config = Config(contact="lenient", precision=precision, early_exit=False)
    cols = paper_box(n)
    names = ("l3", "l4", "c4", "k")
    base = design_from_columns(cols, n, dtype=config.dtype)
    x = jnp.stack([jnp.asarray(cols[k], config.dtype) for k in names], axis=1)

    def cost(xi, d):
        for name, value in zip(names, xi, strict=True):
            d = d.set(name, value)
        return simulate_step(d, config).result.cost

    grad = jax.jit(jax.vmap(jax.grad(cost)))
    t0 = time.perf_counter()
    compiled = grad.lower(x, base).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(x, base))
    run_s = _median_time(lambda: jax.block_until_ready(compiled(x, base)), repeat)
    row = {"case": "grad", "batch": n, "precision": precision, "compile_s": compile_s,
           "run_s": run_s, "designs_per_s": n / run_s,
           "device": jax.devices()[0].device_kind}
    row.update(_memory(n))
    return row


def bench_mjx(n: int, repeat: int) -> dict[str, Any] | None:
    """MJX rollouts of the same planar chain (``benchmarks.mjx_planar``), if available."""
    try:
        from benchmarks.mjx_planar import mjx_designs_per_s
    except ImportError:
        return None
    return {"case": "mjx", "batch": n, **mjx_designs_per_s(paper_box(n), repeat=repeat)}


def _roofline(rows: list[dict[str, Any]], work: dict[str, dict[str, float]],
              device: str) -> None:
    peak = next((v for k, v in PEAKS.items() if k in device), None)
    for row in rows:
        if row["case"] != "jax" or row["precision"] not in work:
            continue
        per_step = work[row["precision"]]
        flops = per_step.get("flops", 0.0) * row["steps_executed"]
        moved = per_step.get("bytes accessed", 0.0) * row["steps_executed"]
        row.update(flops_per_design=flops, bytes_per_design_xla=moved)
        if peak is not None:
            rate = peak[0] if row["precision"] == "f32" else peak[1]
            floor = max(flops / rate, moved / peak[2])
            row.update(roofline_designs_per_s=1.0 / floor if floor else None,
                       achieved_fraction=row["designs_per_s"] * floor)


def _best(rows: list[dict[str, Any]], case: str, **match: Any) -> float | None:
    values = [r["designs_per_s"] for r in rows
              if r["case"] == case and all(r.get(k) == v for k, v in match.items())]
    return max(values) if values else None


def main(argv: list[str] | None = None) -> int:
    """Run the chosen cases and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", default="reference,jax,grad,mjx")
    parser.add_argument("--sizes", default=None, help="comma-separated batch sizes")
    parser.add_argument("--grad-sizes", default=None)
    parser.add_argument("--precision", default="f32,f64")
    parser.add_argument("--contact", default="lenient",
                        help="comma-separated contact modes of the jax case (lenient, strict, "
                             "liftoff)")
    parser.add_argument("--reference-n", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=None, help="JSON path (default benchmarks/results/)")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    backend = jax.default_backend()
    device = jax.devices()[0].device_kind
    gpu = backend == "gpu"
    default_sizes = "1000,10000,100000,1000000,10000000" if gpu else "1,100,1000,10000,100000"
    sizes = [int(s) for s in (args.sizes or default_sizes).split(",")]
    grad_sizes = [int(s) for s in (args.grad_sizes or ("1000,10000" if gpu else "1,100"))
                  .split(",")]
    cases = set(args.cases.split(","))
    precisions = args.precision.split(",")
    rows: list[dict[str, Any]] = []

    def record(row: dict[str, Any] | None) -> None:
        if row is None:
            return
        rows.append(row)
        shown = {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()}
        print(json.dumps(shown), flush=True)

    if "reference" in cases:
        record(bench_reference(args.reference_n))
    work = {}
    if "jax" in cases:
        for precision in precisions:
            work[precision] = step_work(precision)
            for contact in args.contact.split(","):
                for n in sizes:
                    record(bench_jax(n, precision, args.repeat, contact.strip()))
    if "grad" in cases:
        for n in grad_sizes:
            record(bench_grad(n, "f32" if gpu else "f64", args.repeat))
    if "mjx" in cases and gpu:
        record(bench_mjx(min(sizes[-1], 100_000), args.repeat))
    _roofline(rows, work, device)

    summary = {
        "device": device, "backend": backend,
        "reference_designs_per_s": _best(rows, "reference"),
        "cpu_f32_designs_per_s": None if gpu else _best(rows, "jax", precision="f32",
                                                        contact="lenient"),
        "gpu_f32_designs_per_s": _best(rows, "jax", precision="f32", contact="lenient")
        if gpu else None,
        "gpu_f64_designs_per_s": _best(rows, "jax", precision="f64", contact="lenient")
        if gpu else None,
        "mjx_designs_per_s": _best(rows, "mjx"),
        "gpu_grad_designs_per_s": _best(rows, "grad") if gpu else None,
        "cpu_grad_designs_per_s": None if gpu else _best(rows, "grad"),
    }
    meta = {"date": dt.date.today().isoformat(), "jax": jax.__version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "step_work_per_design": work, "command": "python -m benchmarks.run "
            + " ".join(argv or [])}
    out = Path(args.out) if args.out else RESULTS / (
        f"{meta['date']}-{device.replace(' ', '_')}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"summary": summary, "meta": meta, "rows": rows}, indent=2))
    print(json.dumps({"summary": summary}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
