"""How many of a sweep's valid designs (or of a front's designs) walk: 10 straight steps,
and a 10-step path with two turns, in the 3D tripod (MuJoCo C f64, host loop), with the
simulated posture reset and with the ideal one (no reset simulated); why the first step's
settle fails (static margin against the vault over the landed foot); the straight gait's
step-to-step map where a design repeats a step. Writes one JSON file.

    PYTHONPATH=src python benchmarks/walk_valid.py results/valid_steps \\
        benchmarks/results/<date>-cpu-walk.json
    PYTHONPATH=src python benchmarks/walk_valid.py results/valid_region/front \\
        benchmarks/results/<date>-cpu-walk-front.json
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from strider_jax.cli._common import jsonable as _plain  # noqa: E402
from strider_jax.crosscheck._common import split_designs  # noqa: E402
from strider_jax.crosscheck.confirm import designs_from_dir  # noqa: E402
from strider_jax.crosscheck.tripod import rollout_tripod_c, tripod_step  # noqa: E402
from strider_jax.crosscheck.walk import WalkOptions, step_map, walk  # noqa: E402
from strider_jax.crosscheck.walk_reset import RESET_MOTORS  # noqa: E402

TURNS = "LRLLRLRRL"  # steps 2..10: alternating L/R with two repeated letters (two turns)


def _count(values: list[str]) -> dict[str, int]:
    out: dict[str, int] = {}
    for v in values:
        out[v] = out.get(v, 0) + 1
    return out


def _walks(single: object, options: WalkOptions) -> dict[str, object]:
    straight = walk(single, steps=10, path="straight", options=options)
    turns = walk(single, steps=10, path=TURNS, options=options) if straight.steps_taken >= 2 \
        else None
    return {"straight": straight, "turns": turns}


def main(source: str, out: str) -> None:
    kind_front = (Path(source) / "front.parquet").is_file()
    if kind_front:
        import pandas as pd

        n = len(pd.read_parquet(Path(source) / "front.parquet"))
    else:
        from strider_jax.sweep import top_designs

        rows = top_designs(source, n=100000)
        n = int(rows["valid"].sum()) if "valid" in rows else len(rows)
    design, ids, _, _ = designs_from_dir(source, top=n)
    simulated, ideal = WalkOptions(), WalkOptions(reset="ideal")
    load_start = os.getloadavg()
    per = []
    t0 = time.perf_counter()
    for b, single in zip(ids, split_designs(design), strict=True):
        single_step = tripod_step(single, rollout_tripod_c(single, simulated.tripod))
        sim = _walks(single, simulated)
        idl = _walks(single, ideal)
        first = sim["straight"].steps[0].to_row() if sim["straight"].steps else {}
        smap = step_map(single, ideal) if idl["straight"].steps_taken >= 2 else None
        peak = (sim["straight"].steps[0].reset_peak_torque if sim["straight"].steps
                else np.full(len(RESET_MOTORS), np.nan))
        rec = {
            "design_id": int(b),
            "first_reset_peak_torque": dict(zip(RESET_MOTORS, peak.tolist(), strict=True)),
            "single_step": {k: single_step.to_json()[k] for k in
                            ("failure", "stability_margin", "end_lean_deg", "stride",
                             "step_time")},
            "first_step": {k: first.get(k) for k in
                           ("failure", "stride", "step_time", "impact_speed", "touchdown_cg_margin",
                            "tip_energy_ratio", "landing_angle_S_deg", "landing_angle_L_deg",
                            "settle_slip", "reset_slip", "reset_hub_error",
                            "handover_cg_error")},
        }
        for name, res in (("simulated", sim), ("ideal", idl)):
            st, tu = res["straight"], res["turns"]
            rec[name] = {"straight_steps": st.steps_taken, "straight_failure": st.failure,
                         "straight_wall_s": st.wall_s,
                         "turns_steps": tu.steps_taken if tu else st.steps_taken,
                         "turns_failure": tu.failure if tu else st.failure}
        rec["map"] = smap.to_json() if smap else None
        per.append(rec)
        print(json.dumps(_plain(rec)), flush=True)
    wall = time.perf_counter() - t0
    cycle = None
    walkers = [i for i, p in enumerate(per) if p["ideal"]["straight_steps"] >= 1]
    if walkers:  # one step + settle + simulated reset of the first design that takes a step
        single = split_designs(design)[walkers[0]]
        t1, c1 = time.perf_counter(), time.process_time()
        one = walk(single, steps=1, options=simulated)
        cycle = {"design_id": int(ids[walkers[0]]), "failure": one.failure,
                 "wall_s": time.perf_counter() - t1, "cpu_s": time.process_time() - c1,
                 "mujoco_steps": len(one.steps[0].qpos),
                 "simulated_s": len(one.steps[0].qpos) * simulated.tripod.dt,
                 "load_avg": os.getloadavg()}
    summary = {}
    for name in ("simulated", "ideal"):
        taken = np.array([p[name]["straight_steps"] for p in per])
        walls = np.array([p[name]["straight_wall_s"] for p in per])
        summary[name] = {
            "walk_10_straight": int((taken >= 10).sum()),
            "walk_10_two_turns": int(sum(p[name]["turns_steps"] >= 10 for p in per)),
            "steps_taken_histogram": {str(k): int((taken == k).sum()) for k in range(11)},
            "straight_failures": _count([p[name]["straight_failure"] for p in per]),
            "walk_wall_s": {"median": float(np.median(walls)), "max": float(walls.max()),
                            "note": "one design's 10-step straight walk attempt, host wall "
                            "time (ends at the first failure)"},
        }
    def finite(x: object) -> bool:
        return isinstance(x, float) and bool(np.isfinite(x))

    peaks = np.array([[p["first_reset_peak_torque"][m] for m in RESET_MOTORS] for p in per
                      if finite(p["first_step"].get("reset_slip"))])
    first = [(p["first_step"], p["single_step"]) for p in per
             if finite(p["first_step"].get("step_time"))
             and finite(p["single_step"].get("step_time"))]
    tips = [(p["first_step"]["tip_energy_ratio"], p["first_step"]["failure"]) for p in per
            if p["first_step"].get("tip_energy_ratio") is not None]
    maps = [p["map"] for p in per if p["map"]]
    import subprocess

    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                            text=True, cwd=Path(__file__).parent).stdout.strip()
    result = {
        "command": "PYTHONPATH=src python benchmarks/walk_valid.py " + " ".join(sys.argv[1:]),
        "commit": commit, "legs": simulated.legs,
        "source": source, "designs": len(per), "turn_path": "straight first step, then "
        + TURNS,
        "simulated_reset": summary["simulated"], "ideal_reset": summary["ideal"],
        "first_step_failures": _count([str(p["first_step"].get("failure")) for p in per]),
        "single_step_stability_margin_positive": int(sum(
            (p["single_step"]["stability_margin"] or -1.0) > 0.0 for p in per)),
        "tip_energy_ratio_vs_first_step": {
            "ratio_ge_1": _count([f for r, f in tips if r >= 1.0]),
            "ratio_lt_1": _count([f for r, f in tips if r < 1.0])},
        "maps": {"evaluated": len(maps),
                 "failures": _count([m["failure"] for m in maps]),
                 "self_correcting": int(sum(bool(m["self_correcting"]) for m in maps)),
                 "max_abs_eigenvalue": [m["max_abs_eigenvalue"] for m in maps]},
        "first_step_vs_single_step": {
            "note": "the walk's first step (its legs) against today's 3D single step (rod)",
            "step_time_rel_abs_max": max(abs(f["step_time"] / g["step_time"] - 1)
                                         for f, g in first) if first else None,
            "stride_rel_abs_max": max(abs(f["stride"] / g["stride"] - 1)
                                      for f, g in first) if first else None},
        "reset_peak_torque_max_Nm": {
            "note": "largest PD torque per hinge over the first resets that ran (the "
            "front's motor limits are inf: reset_torque is not checked)",
            "resets": len(peaks),
            **({m: float(np.nanmax(peaks[:, j])) for j, m in enumerate(RESET_MOTORS)}
               if len(peaks) else {})},
        "total_wall_s": wall,
        "one_step_cycle": cycle,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "load_avg_start": load_start, "load_avg_end": os.getloadavg()},
        "settings": "WalkOptions() defaults (legs jointed: l1 from the legs, "
        "jointed_design; single_step: today's 3D single step, rod legs, Table 2 l1): "
        "TripodOptions() dt 0.5 ms, mu 1, r 2 cm; settle "
        "<= 8 s (three feet down, hub below 0.05 m/s and rad/s over 0.05 s), reset 3 s + hold "
        "0.2 s, kp 5000, kd 200, slip_tol 1 cm, reset_cg_margin 5 cm; ideal: reset='ideal'",
        "per_design": per,
    }
    with open(out, "w") as fh:
        json.dump(_plain(result), fh, indent=2)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
