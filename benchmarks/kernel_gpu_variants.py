"""The CUDA kernel's compile options, measured side by side on one GPU (issue 27).

The lift-off kernel (:mod:`strider_jax.engines.kernel.gpu`, fp32, or ``--precision f64``)
is latency-bound: 183-190 registers a thread leave about 8 warps a multiprocessor. This
recompiles the same kernel (its Python function, ``numba.cuda.jit``) under each variant,
runs each on the same paper-box designs from the same release states (``t_max`` 1.2 s), and
reports designs/s (median of ``--repeat`` after a warm-up; compile apart), registers and
local memory a thread, and how far its final states are from the first variant's
(``default`` where it runs; failure codes that differ; the largest difference of ``t``,
``y``, relative to their scale). Variants: ``max_registers`` (a cap, spilling, for
occupancy), ``fastmath`` (approximate division, square root and transcendentals,
flush-to-zero, for the kernel's own body), the block size, callees kept out of line
(``ool_*``: one copy of each instead of one a call site, for the instruction cache) and the
queue schedule (``queue*``: a thread that has ended its design takes the next from an
atomic counter). ``--pipeline`` first times the engine end to end under each schedule and
through host arrays.

    python -m benchmarks.kernel_gpu_variants --n 1000000 --out bench-variants.json

The JSON is rewritten after every variant, so a time-out keeps what ran.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

TRIG = ("trig", "trig_near")
TRIG_DYN = (*TRIG, "liftoff_dynamics_cs")
TRIG_DYN_FINISH = (*TRIG_DYN, "_switch_fraction", "interpolate10", "running_statistics")



class Variant(NamedTuple):
    """A build and launch of the lift-off kernel: ``numba.cuda.jit`` options, threads a
    block, functions kept out of line (:func:`strider_jax.engines.kernel.gpu.out_of_line`)
    and the schedule (:data:`strider_jax.engines.kernel.gpu.SCHEDULE`)."""

    name: str
    options: dict[str, Any]
    block: int = 128
    out_of_line: tuple[str, ...] = ()
    schedule: str = "grid"


VARIANTS: list[Variant] = [
    Variant("default", {}),
    Variant("ool_trig", {}, out_of_line=TRIG),
    Variant("ool_trig_dyn", {}, out_of_line=TRIG_DYN),
    Variant("ool_trig_dyn_finish", {}, out_of_line=TRIG_DYN_FINISH),
    Variant("queue", {}, schedule="queue"),
    Variant("queue_block64", {}, 64, schedule="queue"),
    Variant("maxreg168", {"max_registers": 168}),
    Variant("queue_maxreg168", {"max_registers": 168}, schedule="queue"),
    Variant("queue_maxreg152", {"max_registers": 152}, schedule="queue"),
    Variant("queue_maxreg128", {"max_registers": 128}, schedule="queue"),
    Variant("queue_maxreg200", {"max_registers": 200}, schedule="queue"),
    Variant("queue_maxreg232", {"max_registers": 232}, schedule="queue"),
    Variant("queue_ool_trig", {}, out_of_line=TRIG, schedule="queue"),
    Variant("queue_ool_trig_dyn", {}, out_of_line=TRIG_DYN, schedule="queue"),
    Variant("ool_trig_dyn_finish_block64", {}, 64, TRIG_DYN_FINISH),
    Variant("ool_trig_dyn_maxreg128", {"max_registers": 128}, out_of_line=TRIG_DYN),
    Variant("fastmath", {"fastmath": True}),
    Variant("fastmath_ool_trig_dyn", {"fastmath": True}, out_of_line=TRIG_DYN),
    Variant("maxreg128", {"max_registers": 128}),
    Variant("block64", {}, 64),
    Variant("block256", {}, 256),
    Variant("maxreg96", {"max_registers": 96}),
    Variant("fastmath_maxreg128", {"fastmath": True, "max_registers": 128}),
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--precision", choices=("f32", "f64"), default="f32",
                    help="the kernel's precision (the module's fp64 kernels are not capped)")
    ap.add_argument("--variants", default=",".join(v.name for v in VARIANTS))
    ap.add_argument("--out", default="bench-variants.json")
    ap.add_argument("--pipeline", action="store_true",
                    help="first time the engine end to end (simulate_kernel, device hand-off) "
                         "beside the same pipeline through host arrays")
    args = ap.parse_args()

    import jax

    from benchmarks.run import paper_box
    from strider_jax import Config, design_from_columns
    from strider_jax.engines.kernel import engine, gpu
    from strider_jax.engines.kernel.constants import MODE_LIFTOFF
    from strider_jax.physics import modes

    cuda = gpu.cuda
    if args.precision == "f64":
        jax.config.update("jax_enable_x64", True)
    config = Config(precision=args.precision, contact="liftoff", engine="kernel", t_max=1.2)
    dtype = np.dtype(config.dtype)
    design = design_from_columns(paper_box(args.n), args.n, dtype=config.dtype)
    _, params, states = engine._prepare(design, config)
    P = np.array(params, dtype, order="C")
    S0 = np.array(states, dtype, order="C")
    d_P = cuda.to_device(P)
    d_set = cuda.to_device(engine.settings_row(config))
    n_steps = np.int64(modes.n_steps(config))
    wanted = args.variants.split(",")
    out: dict[str, Any] = {"n": args.n, "precision": args.precision,
                           "device": str(jax.devices()[0]),
                           "device_kind": getattr(jax.devices()[0], "device_kind", ""),
                           "variants": {}}
    if args.pipeline:
        out["pipeline"] = _pipeline(design, config, args.repeat)
        print("pipeline", json.dumps(out["pipeline"]), flush=True)
        Path(args.out).write_text(json.dumps(out, indent=2))
    reference = None
    resident = 16 * cuda.get_current_device().MULTIPROCESSOR_COUNT
    for variant in VARIANTS:
        name, options, block, names, schedule = variant
        if name not in wanted:
            continue
        row: dict[str, Any] = variant._asdict()
        try:
            t0 = time.perf_counter()
            queue = schedule == "queue"
            source = getattr(gpu, f"_liftoff{'_queue' if queue else ''}_{args.precision}")
            kernel = cuda.jit(**options)(source.py_func)
            blocks = -(-args.n // block)
            blocks = min(blocks, resident) if queue else blocks

            def launch(kernel: Any = kernel, blocks: int = blocks, block: int = block,
                       names: tuple[str, ...] = names, row: dict[str, Any] = row,
                       queue: bool = queue) -> np.ndarray:
                d_s = cuda.to_device(S0)
                extra = (cuda.to_device(np.zeros(1, np.int64)),) if queue else ()
                with gpu.out_of_line(names) as marked:
                    kernel[blocks, block](d_P, d_s, d_set, n_steps, np.int64(MODE_LIFTOFF),
                                          np.int64(0), *extra)
                if marked:  # the compile's count of definitions marked noinline
                    row["marked_noinline"] = sum(marked)
                cuda.synchronize()
                return d_s.copy_to_host()

            final = launch()
            row["compile_and_first_s"] = time.perf_counter() - t0
            times = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                launch()
                times.append(time.perf_counter() - t0)
            row["run_s"] = statistics.median(times)
            row["designs_per_s"] = args.n / row["run_s"]
            for key, query in (("registers", "get_regs_per_thread"),
                               ("local_bytes", "get_local_mem_per_thread")):
                try:
                    value = getattr(kernel, query)()
                except Exception:  # noqa: BLE001 (numba's CUDA simulator has neither)
                    value = None
                # keyed by signature when the kernel has compiled (one signature here)
                row[key] = next(iter(value.values()), None) if isinstance(value, dict) \
                    else value
            if reference is None:
                reference = final
            row["vs_default"] = _difference(final, reference)
        except Exception as error:  # noqa: BLE001 (a variant that fails is a result)
            row["error"] = f"{type(error).__name__}: {error}"[:500]
        out["variants"][name] = row
        print(name, json.dumps(row), flush=True)
        Path(args.out).write_text(json.dumps(out, indent=2))


def _pipeline(design: Any, config: Any, repeat: int) -> dict[str, Any]:
    """The kernel engine end to end on the GPU, compiled (medians of ``repeat`` after a
    warm-up): ``simulate_kernel`` (JAX's device arrays handed to the kernel in place, the
    final states copied on the device) under each schedule, beside the same stages through
    host arrays (the hand-off before 2026-12-25: device to host, the kernel's own copies,
    host to device) on the grid schedule."""
    import jax
    import jax.numpy as jnp

    from strider_jax.engines.kernel import engine, gpu
    from strider_jax.engines.kernel.engine import simulate_kernel
    from strider_jax.physics import modes

    default = gpu.SCHEDULE

    def device() -> Any:
        return jax.block_until_ready(simulate_kernel(design, config))

    def host() -> Any:
        start, params, states = engine._prepare(design, config)
        dtype = np.dtype(config.dtype)
        rows = gpu.run_cuda(np.array(params, dtype), np.array(states, dtype),
                            engine.settings_row(config), modes.n_steps(config),
                            engine._MODES[config.contact], 0)
        result, _ = engine._finish(design, start, jnp.asarray(rows), config)
        return jax.tree.map(np.asarray, result)

    row: dict[str, Any] = {}
    runs = [(f"device_handoff_{schedule}", device, schedule) for schedule in ("grid", "queue")]
    for name, run, schedule in [*runs, ("host_handoff_grid", host, "grid")]:
        gpu.SCHEDULE = schedule
        run()
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            run()
            times.append(time.perf_counter() - t0)
        row[f"{name}_s"] = statistics.median(times)
        row[f"{name}_designs_per_s"] = design.k.shape[0] / row[f"{name}_s"]
    gpu.SCHEDULE = default
    return row


def _difference(final: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Failure codes that differ (fraction) and the largest relative difference of the
    end time and the final joint state between two runs' final state rows."""
    t, fail, y = 20, 25, slice(0, 10)  # the state row (engines/kernel/layout.py)
    scale_y = max(float(np.nanmax(np.abs(reference[:, y]))), 1e-30)
    return {"failure_differs": float(np.mean(final[:, fail] != reference[:, fail])),
            "max_dt_s": float(np.nanmax(np.abs(final[:, t] - reference[:, t]))),
            "max_dy_rel": float(np.nanmax(np.abs(final[:, y] - reference[:, y])) / scale_y)}


if __name__ == "__main__":
    main()
