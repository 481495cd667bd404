"""The paper-compatible model against the lift-off model: writes ``docs/liftoff.md``.

1. Table 2 in both models (and in the independent reference), and why it does not step
   with its foot held by the ground.
2. The paper's design space (l3 0.5-1.5 m, l4 0.5-1.5 m, c4 0-0.75 m, k 1-10 N m/rad) on
   the grid of ``sweeps/paper_grid.toml``, simulated with ``contact=lenient`` and
   ``contact=liftoff`` (mu = 0.8, and a low-friction floor, mu = 0.3): which designs still
   step, how the best design moves.
3. The smallest change of Table 2 that makes it step: one-parameter scans of the start pose
   (shank angle, CG offset), the rotator gain k, the flexure set point phi0 (a torque at
   release) and mu, and two-parameter scans of their pairs.

Usage (fp64; a GPU takes ~3 min, the 2-core CPU ~1 h; ``--quick`` is a coarse check)::

    python benchmarks/liftoff_study.py [--out docs/liftoff.md] [--quick] [--chunk N]
"""

from __future__ import annotations

import argparse
import math
import platform
import time
from pathlib import Path
from typing import Any

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from strider_jax import Config, Failure, design_from_columns, make_design, simulate  # noqa: E402
from strider_jax.table import results_frame  # noqa: E402

GRID = {"l3": (0.5, 1.5, 11), "l4": (0.5, 1.5, 11), "c4": (0.0, 0.75, 6)}  # sweeps/paper_grid.toml
K_VALUES = (1.0, 5.0, 10.0)
QUICK_GRID = {"l3": (0.5, 1.5, 5), "l4": (0.5, 1.5, 5), "c4": (0.0, 0.75, 6)}
# one-parameter scans around Table 2: (low, high, number) and the scale that makes
# changes of different parameters comparable ("one unit of change")
SCANS = {
    "shank_angle0_deg": (-30.0, 30.0, 241, 10.0),
    "cg_offset": (-0.1, 0.5, 241, 0.05),
    "k": (0.0, 200.0, 201, 5.0),
    "phi0": (-0.6, 0.6, 241, 0.1),
    "mu": (0.0, 0.8, 161, 0.1),
}
PAIRS = [("shank_angle0_deg", "k"), ("cg_offset", "k"), ("phi0", "k"),
         ("shank_angle0_deg", "cg_offset"), ("phi0", "shank_angle0_deg"),
         ("phi0", "cg_offset")]
PAIR_RANGES = {"shank_angle0_deg": (-30.0, 30.0), "cg_offset": (-0.05, 0.3), "k": (0.0, 60.0),
               "phi0": (-0.4, 0.4)}
TABLE2 = {name: float(make_design().get(name)) for name in (*SCANS, "l3", "l4", "c4")}
REPORT = ["step_time", "stride", "step_speed", "max_clearance", "impact_vx", "impact_vy",
          "cg_height_change", "liftoff_time", "slide_distance", "initial_penetration", "cost"]


def _run(columns: dict[str, np.ndarray], contact: str, chunk: int,
         **fixed: float) -> pd.DataFrame:
    """Simulate every design (fixed-size chunks: one compile per contact mode)."""
    n = len(next(iter(columns.values())))
    config = Config(contact=contact)
    frames = []
    for start in range(0, n, chunk):
        stop = min(start + chunk, n)
        part = {name: np.asarray(col[start:stop], float) for name, col in columns.items()}
        pad = chunk - (stop - start)
        part = {name: np.concatenate([c, np.repeat(c[-1:], pad)]) for name, c in part.items()}
        part.update({name: np.full(chunk, value) for name, value in fixed.items()})
        design = design_from_columns(part, chunk)
        result = jax.device_get(simulate(design, config).result)
        frames.append(results_frame(design, result).iloc[: stop - start])
    frame = pd.concat(frames, ignore_index=True)
    frame["design_id"] = np.arange(n)
    return frame


def _grid(spec: dict[str, tuple[float, float, int]]) -> dict[str, np.ndarray]:
    axes = {name: np.linspace(lo, hi, num) for name, (lo, hi, num) in spec.items()}
    axes["k"] = np.asarray(K_VALUES)
    mesh = np.meshgrid(*axes.values(), indexing="ij")
    cols = {name: m.ravel() for name, m in zip(axes, mesh, strict=True)}
    ok = cols["c4"] <= cols["l4"]
    return {name: c[ok] for name, c in cols.items()}


def _counts(frame: pd.DataFrame) -> dict[str, int]:
    counts = frame["failure"].value_counts()
    return {m.label: int(counts.get(m.label, 0)) for m in Failure if counts.get(m.label, 0)}


def _fmt(x: Any, digits: int = 4) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}g}"


def _table(rows: list[dict[str, Any]], columns: list[str]) -> str:
    out = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    out += ["| " + " | ".join(_fmt(r.get(c)) for c in columns) + " |" for r in rows]
    return "\n".join(out)


def _best(frame: pd.DataFrame, n: int = 5) -> pd.DataFrame:
    return frame[frame["failure"] == "ok"].nsmallest(n, "cost")


def grid_section(chunk: int, quick: bool) -> tuple[str, dict[str, pd.DataFrame]]:
    cols = _grid(QUICK_GRID if quick else GRID)
    runs = {"lenient": _run(cols, "lenient", chunk),
            "liftoff, mu = 0.8": _run(cols, "liftoff", chunk),
            "liftoff, mu = 0.3": _run(cols, "liftoff", chunk, mu=0.3)}
    n = len(cols["l3"])
    spec = QUICK_GRID if quick else GRID
    axes = ", ".join(f"{k} {lo:g}-{hi:g} ({num})" for k, (lo, hi, num) in spec.items())
    lines = ["## 2. The paper's design space in both models\n",
             f"Grid: {axes}, k in {list(K_VALUES)}; {n} designs with c4 <= l4 (every other "
             f"parameter at Table 2 / the documented defaults).\n"]
    labels = [m.label for m in Failure]
    rows = []
    for name, frame in runs.items():
        c = _counts(frame)
        rows.append({"model": name, **{lab: c.get(lab, 0) for lab in labels}})
    used = [lab for lab in labels if any(r[lab] for r in rows)]
    lines += ["Outcomes (number of designs):\n", _table(rows, ["model", *used]), ""]
    base = runs["lenient"]["failure"] == "ok"
    for name in ("liftoff, mu = 0.8", "liftoff, mu = 0.3"):
        lift = runs[name]["failure"]
        still = int((base & (lift == "ok")).sum())
        new = int((~base & (lift == "ok")).sum())
        lost = runs[name][base & (lift != "ok")]["failure"].value_counts()
        lost = ", ".join(f"{k} {int(v)}" for k, v in lost.items() if v)
        lines.append(f"- **{name}**: {still} of the {int(base.sum())} designs that step in the "
                     f"paper-compatible model still step; {new} step only here. The others "
                     f"end as: {lost or 'none'}.")
    lines.append("")
    # where they still step: fraction of designs stepping along each axis
    for axis in ("l3", "l4", "c4", "k"):
        rows = []
        for value in np.unique(cols[axis]):
            sel = cols[axis] == value
            row = {axis: value}
            for name, frame in runs.items():
                row[name] = float((frame["failure"][sel] == "ok").mean())
            rows.append(row)
        lines += [f"Fraction of designs that step, by {axis}:\n",
                  _table(rows, [axis, *runs]), ""]
    lines += ["Best designs (lowest Table 1 cost among those that step):\n"]
    rows = []
    for name, frame in runs.items():
        for _, r in _best(frame, 3).iterrows():
            rows.append({"model": name, **{c: r[c] for c in ("l3", "l4", "c4", "k")},
                         **{c: r[c] for c in REPORT}})
    lines += [_table(rows, ["model", "l3", "l4", "c4", "k", *REPORT]), ""]
    return "\n".join(lines), runs


def table2_section(chunk: int) -> tuple[str, pd.DataFrame]:
    from strider_jax.reference import simulate_reference

    one = {"l3": np.array([TABLE2["l3"]])}
    rows = []
    start_lean = float("nan")
    for contact in ("lenient", "liftoff"):
        r = _run(one, contact, chunk).iloc[0]
        start_lean = float(r["start_lean_deg"])
        rows.append({"model": f"{contact} (JAX)", "failure": r["failure"],
                     **{c: r[c] for c in (*REPORT, "end_lean_deg")}})
    t0 = time.perf_counter()
    ref = simulate_reference({"contact": "liftoff"})
    ref_s = time.perf_counter() - t0
    rows.append({"model": "liftoff (reference)", "failure": ref.failure,
                 **{c: ref.metrics[c] for c in (*REPORT, "end_lean_deg")}})
    lenient, lift = rows[0], rows[1]
    jammed = (lift["failure"] == "no_liftoff" and ref.failure == "no_liftoff"
              and lift["liftoff_time"] < Config().t_max - 0.01)
    text = [
        "## 1. Table 2 with its foot on the ground\n",
        _table(rows, ["model", "failure", *REPORT, "end_lean_deg"]), "",
        f"(The reference: the independent sympy/SciPy DOP853 implementation, {ref_s:.1f} s. "
        "For a failed step the JAX metrics are those of the final state, the reference's are "
        "undefined (-); `liftoff_time` of a foot that never lifted is the time the run "
        "ended.)\n",
    ]
    if jammed:
        text.append(
            "**Table 2 does not step when its foot cannot pass through the ground.** Released "
            "with the foot held by the ground, the swing leg cannot fall: the ground carries "
            "part of its weight, the shank stays near vertical, so the self-excited rotator "
            "torque (-k theta_sh) stays near zero and never starts the swing. The robot tips "
            "forward about the stance pin with the swing foot planted behind it; after "
            f"{lift['liftoff_time']:.3f} s (stance lean {start_lean:.2f} deg -> "
            f"{lift['end_lean_deg']:.1f} deg) the friction needed to hold the foot exceeds "
            "mu lambda_n, and the slide it would start has no solution (Painleve: the leg is "
            "a strut dragged at a shallow angle, with mu above the critical friction): the "
            "foot jams, `no_liftoff`, in the JAX model and in the reference alike. The "
            "paper-compatible step exists only because the unsupported foot first falls "
            f"{lenient['initial_penetration'] * 100:.1f} cm through the floor.\n")
    else:
        text.append(f"Table 2 in the lift-off model: `{lift['failure']}` (JAX), "
                    f"`{ref.failure}` (reference).\n")
    return "\n".join(text), pd.DataFrame(rows)


def _closest(frame: pd.DataFrame, names: tuple[str, ...]) -> pd.Series | None:
    ok = frame[frame["failure"] == "ok"]
    if ok.empty:
        return None
    dist = np.sqrt(sum(((ok[n] - TABLE2[n]) / SCANS[n][3]) ** 2 for n in names))
    return ok.assign(distance=dist).nsmallest(1, "distance").iloc[0]


def change_section(chunk: int, quick: bool) -> str:
    lines = ["## 3. The smallest change of Table 2 that makes it step (mu = 0.8)\n",
             "Every other parameter at Table 2. Changes are compared in units of "
             + ", ".join(f"{n} {SCANS[n][3]:g}" for n in SCANS)
             + " (the distance below is measured in these units).\n",
             "One parameter at a time:\n"]
    rows = []
    for name, (lo, hi, num, _) in SCANS.items():
        values = np.linspace(lo, hi, max(num // (8 if quick else 1), 9))
        frame = _run({name: values}, "liftoff", chunk)
        ok = frame[frame["failure"] == "ok"]
        best = _closest(frame, (name,))
        counts = ", ".join(f"{k} {v}" for k, v in _counts(frame).items())
        row = {"parameter": name, "Table 2": TABLE2[name], "range": f"{lo:g} .. {hi:g}",
               "stepping values": f"{len(ok)} of {len(frame)}", "outcomes": counts}
        if best is not None:
            row.update({"closest that steps": best[name],
                        "change": best[name] - TABLE2[name], "step_time": best["step_time"],
                        "stride": best["stride"], "cost": best["cost"],
                        "slide_distance": best["slide_distance"]})
        rows.append(row)
    lines += [_table(rows, ["parameter", "Table 2", "range", "stepping values",
                            "closest that steps", "change", "step_time", "stride",
                            "slide_distance", "cost", "outcomes"]), ""]
    lines += ["Two parameters at a time (a 41 x 41 grid each; 11 x 11 with --quick):\n"]
    rows = []
    num = 11 if quick else 41
    for a, b in PAIRS:
        va = np.linspace(*PAIR_RANGES[a], num)
        vb = np.linspace(*PAIR_RANGES[b], num)
        ma, mb = (m.ravel() for m in np.meshgrid(va, vb, indexing="ij"))
        frame = _run({a: ma, b: mb}, "liftoff", chunk)
        best = _closest(frame, (a, b))
        row = {"pair": f"{a}, {b}",
               "stepping": f"{int((frame['failure'] == 'ok').sum())} of {len(frame)}"}
        if best is not None:
            row.update({a_or_b: f"{n} = {best[n]:.4g}" for a_or_b, n in (("a", a), ("b", b))})
            row.update({"distance": best["distance"], "step_time": best["step_time"],
                        "stride": best["stride"], "cost": best["cost"]})
        rows.append(row)
    lines += [_table(rows, ["pair", "stepping", "a", "b", "distance", "step_time", "stride",
                            "cost"]), ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/liftoff.md")
    parser.add_argument("--quick", action="store_true", help="coarse grids (a CPU check)")
    parser.add_argument("--chunk", type=int, default=None,
                        help="designs per compiled batch (default 8192 on GPU, 512 on CPU)")
    args = parser.parse_args()
    gpu = any(d.platform == "gpu" for d in jax.devices())
    chunk = args.chunk or (8192 if gpu else 512)
    t0 = time.perf_counter()
    t2_text, _ = table2_section(chunk)
    grid_text, _ = grid_section(chunk, args.quick)
    change_text = change_section(chunk, args.quick)
    elapsed = time.perf_counter() - t0
    device = jax.devices()[0]
    header = [
        "# The lift-off model against the paper-compatible model\n",
        "*Written by `benchmarks/liftoff_study.py`"
        + (" --quick" if args.quick else "") + "; do not edit by hand. The model: "
        "`docs/model-liftoff.md`.*\n",
        f"Run: {elapsed:.0f} s on {device.device_kind} ({device.platform}), JAX "
        f"{jax.__version__}, Python {platform.python_version()}, fp64, dt = 1 ms, "
        f"t_max = 2.5 s, chunks of {chunk} designs.\n",
    ]
    text = "\n".join([*header, t2_text, grid_text, change_text])
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text)
    print(text)


if __name__ == "__main__":
    main()
