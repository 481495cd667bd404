"""One benchmark harness: the scalar reference, JAX on CPU/GPU (f32, f64), reverse-mode
gradients and MJX, on the same designs, in one run on one machine.

Usage (from the repository root)::

    python -m benchmarks.run                       # every case that this machine can run
    python -m benchmarks.run --cases reference,jax,grad --sizes 1,100,1000
    python -m benchmarks.run --cases jax --precision f32,f64 --sizes 1e3,1e5,1e6 \\
        --contact lenient,liftoff --engines xla,fused
    python -m benchmarks.run --cases jax --contact liftoff --engines xla,fused,kernel \
        --sizes 1024 --t-max 1.2                   # the kernel targets (issue 27)

Designs: uniform in the paper's box (l3, l4 in [0.5, 1.5] m, c4 in [0, min(0.75, l4)] m,
k in [1, 10] N m/rad), seed 0, dt = 1 ms, t_max = 2.5 s (``--t-max``), each batch run until
every design has ended. The jax case runs each engine (``xla``: one vmapped loop until the
slowest design; ``fused``: lane refill, :mod:`strider_jax.engines.fused`; ``kernel``: numba,
one native loop per design, :mod:`strider_jax.engines.kernel`, timed end to end with its
JAX release state and metrics) on the same designs in one process, interleaved. Compile time
is measured apart (``lower().compile()``; for the kernel the first call, which loads numba's
disk cache where it holds the program, and ``kernel_compile_s``: a cold compile in a child
process with an empty cache); run times are the median of ``--repeat`` runs after one
warm-up; design-steps are the RK4 steps the designs take (``State.step``). Results go to
``benchmarks/results/<date>-<device>.json`` with a top-level ``summary``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"
BOX = {"l3": (0.5, 1.5), "l4": (0.5, 1.5), "c4": (0.0, 0.75), "k": (1.0, 10.0)}

# Peak rates used for the roofline, per card: (fp32 FLOP/s, fp64 FLOP/s, bytes/s), from the
# vendors' datasheets (non-tensor-core FMA rates; HBM bandwidth).
HAND_FLOP_PER_STEP = 1.7e3
"""Hand count of one RK4 step with its events and statistics [flop] (README)."""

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


def step_work(precision: str, contact: str = "lenient", batch: int = 1024) -> dict[str, float]:
    """FLOPs and bytes of one vmapped RK4 step per design of the contact mode, from XLA's
    cost analysis (a while loop's body is counted once by XLA, so the step is analysed on
    its own)."""
    import jax

    from strider_jax import Config, design_from_columns
    from strider_jax.physics.model import chain_constants
    from strider_jax.physics.modes import contact_mode

    config = Config(precision=precision, contact=contact)
    mode = contact_mode(config)
    design = design_from_columns(paper_box(batch), batch, dtype=config.dtype)

    def one(d):
        consts = chain_constants(d)
        return mode.step(d, consts, mode.initial_state(d, consts, config), config)

    def step_only(d, s):
        return mode.step(d, chain_constants(d), s, config)

    states = jax.jit(jax.vmap(one))(design)
    compiled = jax.jit(jax.vmap(step_only)).lower(design, states).compile()
    work = _cost_analysis(compiled)
    return {key: value / batch for key, value in work.items()}


def kernel_cold_compile(precision: str, contact: str) -> dict[str, float] | None:
    """Seconds to compile the kernel engine's loop for one precision and contact mode from
    an empty numba cache (a child process; its import of numba and the package excluded):
    ``{"wall_s", "cpu_s"}`` (the compiler is single-threaded, so on a shared machine its CPU
    seconds are what an idle one would wait), or None where it fails."""
    import os
    import subprocess
    import sys
    import tempfile

    code = ("import time, numpy as np\n"
            "from strider_jax.core.config import Config\n"
            "from strider_jax.engines.kernel.engine import _MODES, _compiled\n"
            f"c = Config(precision='{precision}', contact='{contact}')\n"
            "t, cpu = time.perf_counter(), time.process_time()\n"
            "run = _compiled('cpu', np.dtype(c.dtype).name, _MODES[c.contact])\n"
            "assert not isinstance(run, str), run\n"
            "print(time.perf_counter() - t, time.process_time() - cpu)\n")
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=False)
    try:
        wall, cpu = (float(x) for x in done.stdout.strip().splitlines()[-1].split())
        return {"wall_s": wall, "cpu_s": cpu}
    except (ValueError, IndexError):
        print(f"kernel compile failed: {done.stderr[-500:]}", flush=True)
        return None


def bench_engines(n: int, precision: str, repeat: int, contact: str = "lenient",
                  engines: tuple[str, ...] = ("xla", "fused"),
                  lanes: tuple[int | None, ...] = (None,),
                  t_max: float = 2.5) -> list[dict[str, Any]]:
    """Forward simulation of ``n`` designs on the default JAX device with each engine.

    The engines run on the same device-resident designs in one process, interleaved
    (xla, fused, xla, fused, ...), each after its own compilation (timed apart); the fused
    engine once per entry of ``lanes`` (None: :func:`default_lanes`). Design-steps
    are the RK4 steps the designs actually take (``State.step``, the same in both engines);
    ``lane_steps`` is what an engine computes (the XLA engine: batch x blocks of the
    slowest design; the fused engine: lanes x blocks run).
    """
    from functools import partial

    import jax

    from strider_jax import Config, design_from_columns
    from strider_jax.engines.fused import DEFAULT_BLOCK, _fused_jit, default_lanes
    from strider_jax.engines.kernel.engine import kernel_target, simulate_kernel
    from strider_jax.physics.simulate import _simulate_jit

    config = Config(precision=precision, contact=contact, engine="xla", t_max=t_max)
    design = jax.device_put(design_from_columns(paper_box(n), n, dtype=config.dtype))
    variants = [("xla", n)] if "xla" in engines else []
    if "fused" in engines:
        for count in dict.fromkeys(min(n, x or default_lanes()) for x in lanes):
            variants.append(("fused", count))
    if "kernel" in engines:
        variants.append(("kernel", n))
    calls, compile_s = {}, {}
    for key in variants:
        t0 = time.perf_counter()
        if key[0] == "xla":
            calls[key] = _simulate_jit.lower(design, config).compile()
        elif key[0] == "fused":
            calls[key] = _fused_jit.lower(design, config, key[1], DEFAULT_BLOCK, 1).compile()
        else:
            calls[key] = partial(simulate_kernel, config=config.replace(engine="kernel"),
                                 with_steps=True)
            jax.block_until_ready(calls[key](design))  # numba compile or cache load, jit
        compile_s[key] = time.perf_counter() - t0
    outs = {k: jax.block_until_ready(f(design)) for k, f in calls.items()}  # warm-up
    times: dict[Any, list[float]] = {k: [] for k in variants}
    for _ in range(repeat):
        for key, fn in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn(design))
            times[key].append(time.perf_counter() - t0)
    counted = [k for k in variants if k[0] != "xla"]
    steps = int(np.sum(np.asarray(outs[counted[0]][1], np.int64))) if counted else None
    rows = []
    for key in variants:
        engine, n_lanes = key
        run_s = statistics.median(times[key])
        if engine == "xla":
            result = outs[key].result
            slowest = int(np.max(np.asarray(result.step_time)) / config.dt + 0.5)
            lane_steps = n * -(-slowest // config.block_size) * config.block_size
        elif engine == "fused":
            result, _, blocks = outs[key]
            lane_steps = int(blocks) * DEFAULT_BLOCK * n_lanes
        else:
            result, lane_steps = outs[key][0], steps
        row = {"case": "jax", "engine": engine, "batch": n, "precision": precision,
               "contact": contact, "t_max": t_max, "compile_s": compile_s[key],
               "run_s": run_s,
               "run_s_all": times[key], "designs_per_s": n / run_s,
               "design_steps": steps, "lane_steps": lane_steps,
               "design_steps_per_s": None if steps is None else steps / run_s,
               "lanes": n_lanes,
               "ok": int(np.sum(np.asarray(result.failure) == 0)),
               "device": jax.devices()[0].device_kind}
        if engine == "kernel":
            row["kernel_target"] = kernel_target()
        row.update(_memory(n))
        rows.append(row)
    return rows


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
    from strider_jax.physics.simulate import simulate_step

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


def bench_mjx(n: int, repeat: int, distinct: int | None = None) -> list[dict[str, Any]]:
    """MJX rollouts of the same planar chain against both JAX engines
    (:func:`benchmarks.mjx_planar.bench`, f32); [] where mujoco-mjx is missing."""
    try:
        from benchmarks.mjx_planar import bench
    except ImportError:
        return []
    try:
        rows = bench(n, "f32", repeat, seed=0, distinct=distinct)
    except ImportError as err:
        print(f"mjx: {err}", flush=True)
        return []
    return [{"case": "mjx" if r["engine"] == "mjx" else "mjx_jax", **r} for r in rows]


def _peak_fraction(rows: list[dict[str, Any]], work: dict[str, dict[str, float]],
                   device: str) -> None:
    """Arithmetic per design-step and the fraction of the card's FMA peak it reaches.

    ``flop_per_step_hand`` is the hand count of ``benchmarks/README.md`` (1.7 kflop, a
    lenient step; a lift-off step costs more, so its fraction is a lower bound);
    ``xla_flops_per_step`` and ``xla_bytes_per_step`` are XLA's cost analysis of one
    vmapped step, an upper bound on both (it counts every select and every unfused
    intermediate, most of which never reach device memory): no memory roofline is
    drawn from them.
    """
    peak = next((v for k, v in PEAKS.items() if k in device), None)
    for row in rows:
        if row["case"] != "jax" or not row.get("design_steps_per_s"):
            continue
        per_step = work.get(f"{row['precision']}/{row['contact']}", {})
        row.update(flop_per_step_hand=HAND_FLOP_PER_STEP,
                   xla_flops_per_step=per_step.get("flops"),
                   xla_bytes_per_step=per_step.get("bytes accessed"))
        if peak is not None:
            rate = peak[0] if row["precision"] == "f32" else peak[1]
            row["peak_fraction"] = row["design_steps_per_s"] * HAND_FLOP_PER_STEP / rate


def _best(rows: list[dict[str, Any]], case: str, **match: Any) -> float | None:
    """The highest designs/s of the rows of ``case`` matching every ``match`` item."""
    values = [r["designs_per_s"] for r in rows
              if r["case"] == case and all(r.get(k) == v for k, v in match.items())]
    return max(values) if values else None



def _cpu_name() -> str:
    """The host CPU as LLVM names it (e.g. ``znver5``; it sets what numba compiles for),
    else the platform's processor string."""
    try:
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name())
    except Exception:  # noqa: BLE001 (no llvmlite: the name only)
        return platform.processor() or "unknown"


def _load_average() -> str:
    try:
        return Path("/proc/loadavg").read_text().strip()
    except OSError:
        return "n/a"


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
    parser.add_argument("--engines", default="xla,fused,kernel",
                        help="comma-separated engines of the jax case (xla, fused, kernel)")
    parser.add_argument("--t-max", type=float, default=2.5,
                        help="simulation window of the jax case [s] (issue 27's table: 1.2)")
    parser.add_argument("--lanes", default="auto",
                        help="comma-separated lane counts of the fused engine, each measured "
                             "(auto: the backend's default)")
    parser.add_argument("--mjx-batch", type=int, default=4096)
    parser.add_argument("--mjx-distinct", type=int, default=None,
                        help="distinct MJX models, tiled up to --mjx-batch (host preparation "
                             "costs ~0.1 s a model)")
    parser.add_argument("--reference-n", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", default=None, help="JSON path (default benchmarks/results/)")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    backend = jax.default_backend()
    device = jax.devices()[0].device_kind
    gpu = backend == "gpu"
    default_sizes = "1000,10000,100000,1000000" if gpu else "100,1000,10000"
    sizes = [int(float(s)) for s in (args.sizes or default_sizes).split(",")]
    grad_sizes = [int(s) for s in (args.grad_sizes or ("1000,10000" if gpu else "1,100"))
                  .split(",")]
    cases = set(args.cases.split(","))
    precisions = args.precision.split(",")
    engines = tuple(e.strip() for e in args.engines.split(","))
    lanes = tuple(None if x.strip() == "auto" else int(float(x)) for x in args.lanes.split(","))
    if not set(engines) <= {"xla", "fused", "kernel"}:
        raise SystemExit(f"--engines {args.engines!r}: allowed xla, fused, kernel")
    rows: list[dict[str, Any]] = []
    work: dict[str, dict[str, float]] = {}
    meta = {"date": dt.date.today().isoformat(), "jax": jax.__version__,
            "python": platform.python_version(), "machine": platform.machine(),
            "step_work_per_design": work, "command": "python -m benchmarks.run "
            + " ".join(sys.argv[1:] if argv is None else argv), "cpu": _cpu_name(),
            "load_average_start": _load_average()}
    out = Path(args.out) if args.out else RESULTS / (
        f"{meta['date']}-{device.replace(' ', '_')}.json")
    out.parent.mkdir(parents=True, exist_ok=True)

    kernel_compile: dict[str, Any] = {}  # cold compile per precision/contact, and max

    def best(case: str, **match: Any) -> float | None:
        return _best(rows, case, **match)

    def summary() -> dict[str, Any]:
        on = (lambda v: v) if gpu else (lambda v: None)  # noqa: E731
        off = (lambda v: None) if gpu else (lambda v: v)  # noqa: E731
        lenient = {"case": "jax", "contact": "lenient"}
        liftoff = {"case": "jax", "contact": "liftoff"}
        return {
            # issue 27: liftoff, paper box, every batch and window measured (rows say which)
            "cpu_f64_kernel_designs_per_s": off(best(**liftoff, precision="f64",
                                                     engine="kernel")),
            "cpu_f64_xla_designs_per_s": off(best(**liftoff, precision="f64", engine="xla")),
            "cpu_f32_kernel_designs_per_s": off(best(**liftoff, precision="f32",
                                                     engine="kernel")),
            "cpu_f32_xla_designs_per_s": off(best(**liftoff, precision="f32", engine="xla")),
            "cpu_f64_fused_designs_per_s": off(best(**liftoff, precision="f64",
                                                    engine="fused")),
            "cpu_f32_fused_designs_per_s": off(best(**liftoff, precision="f32",
                                                    engine="fused")),
            "gpu_f32_kernel_designs_per_s": on(best(**liftoff, precision="f32",
                                                    engine="kernel")),
            "gpu_f32_xla_designs_per_s": on(best(**liftoff, precision="f32", engine="xla")),
            "kernel_compile_s": kernel_compile.get("max"),
            "kernel_compile_cpu_s": kernel_compile.get("max_cpu"),
            "backend": backend, "device": device,
            "gpu_f32_designs_per_s": on(best(**lenient, precision="f32", engine="fused")),
            "gpu_f32_lenient_xla_designs_per_s": on(best(**lenient, precision="f32",
                                                         engine="xla")),
            "gpu_f64_designs_per_s": on(best(**lenient, precision="f64", engine="fused")),
            "mjx_designs_per_s": best("mjx"),
            "cpu_f32_designs_per_s": off(best(**lenient, precision="f32")),
            "cpu_f32_lenient_xla_designs_per_s": off(best(**lenient, precision="f32",
                                                          engine="xla")),
            "gpu_f64_xla_designs_per_s": on(best(**lenient, precision="f64", engine="xla")),
            "liftoff_f32_designs_per_s": best("jax", contact="liftoff", precision="f32"),
            "reference_designs_per_s": best("reference"),
            "gpu_grad_designs_per_s": on(best("grad")),
            "cpu_grad_designs_per_s": off(best("grad")),
        }

    def save() -> None:  # after every row, so a time-boxed run keeps what it measured
        _peak_fraction(rows, work, device)
        out.write_text(json.dumps({"summary": summary(), "meta": meta, "rows": rows},
                                  indent=2))

    def record(new: dict[str, Any] | list[dict[str, Any]] | None) -> None:
        for row in [new] if isinstance(new, dict) else (new or []):
            rows.append(row)
            shown = {k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in row.items()
                     if k != "run_s_all"}
            print(json.dumps(shown), flush=True)
        save()

    if "reference" in cases:
        record(bench_reference(args.reference_n))
    if "mjx" in cases and gpu:  # first: a time-boxed run loses the largest batches instead
        try:
            record(bench_mjx(args.mjx_batch, args.repeat, args.mjx_distinct))
        except (Exception, SystemExit) as err:  # noqa: BLE001 - MJX is optional; go on
            print(f"mjx failed: {type(err).__name__}: {err}", flush=True)
    if "jax" in cases:
        for precision in precisions:
            for contact in (c.strip() for c in args.contact.split(",")):
                work[f"{precision}/{contact}"] = step_work(precision, contact)
                if "kernel" in engines and not gpu:
                    cold = kernel_cold_compile(precision, contact)
                    if cold is not None:
                        kernel_compile[f"{precision}/{contact}"] = cold
                        kernel_compile["max"] = max(cold["wall_s"],
                                                    kernel_compile.get("max", 0.0))
                        kernel_compile["max_cpu"] = max(cold["cpu_s"],
                                                        kernel_compile.get("max_cpu", 0.0))
                        meta["kernel_compile_s"] = kernel_compile
                for n in sizes:
                    record(bench_engines(n, precision, args.repeat, contact, engines,
                                         lanes, args.t_max))
    if "grad" in cases:
        for n in grad_sizes:
            record(bench_grad(n, "f32" if gpu else "f64", args.repeat))
    save()
    print(json.dumps({"summary": summary()}, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
