"""3D confirmation of the top-20 robust designs (issue 15, item 5): the measured target
">= 90 % of the top-20 robust designs step validly in 3D, step time and stride within 5 %".

Steps, each a ``strider`` command in its own process (wall time measured around it):

1. ``strider sweep sweeps/valid_steps.toml --out WORK/sweep`` (1024 Sobol designs, lift-off
   contact, release pose free);
2. ``strider refine --from WORK/sweep --top 20 --method constrained --steps STEPS
   --out WORK/refine --json``: the 20 starts with the lowest ``robust_cost`` among the
   sweep's 80 best, refined by the augmented Lagrangian over 16 perturbed copies;
3. ``strider robust WORK/sweep --top 20 --samples 16 --out WORK/robust --json``: the second
   set, the sweep's 20 best designs ranked by ``robust_cost`` without refinement;
4. ``strider crosscheck --model 3d --from WORK/refine --json`` and the same on
   ``WORK/robust``: each design, release pose included, in the 3D tripod (MuJoCo C f64 on a
   CPU, dt = 0.5 ms, sphere feet r = 2 cm, mu = 1, swing foot in contact) against the
   planar lift-off model (:mod:`strider_jax.crosscheck.confirm`);
5. diagnostic: the robust set's first 8 designs again with 5 mm feet (``--radius-check``).

With ``--reuse`` a step whose output already exists in ``WORK`` is not run again (its wall
time is then the one recorded in ``WORK/timings.json`` by the run that made it).

Writes ``OUT`` (default ``benchmarks/results/<date>-cpu-confirm3d.json``): per set the
per-design rows of ``confirm``, its ``summary`` (``fraction_valid_3d``,
``fraction_confirmed``, ``max_step_time_rel_diff``, ``max_stride_rel_diff``,
``target_met``, ``reasons``, ...), the refinement's summary, the wall time of every step
and the machine.

Usage::

    PYTHONPATH=src python benchmarks/confirm3d_top20.py --work /tmp/c3d --steps 10
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _strider(args: list[str], stdout: Path | None) -> float:
    """Run ``strider ARGS`` (this interpreter, this checkout's ``src``); wall time [s]."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep
           + os.environ.get("PYTHONPATH", "")}
    cmd = [sys.executable, "-m", "strider_jax.cli", *args]
    print("$ strider " + " ".join(args), file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    out = subprocess.run(cmd, env=env, cwd=ROOT, check=True, stdout=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    if stdout is not None:
        stdout.write_text(out.stdout)
    print(f"  {wall:.1f} s", file=sys.stderr, flush=True)
    return wall


def radius_check(work: Path, radius: float, top: int, reuse: bool) -> dict[str, Any]:
    """Diagnostic: the robust set's first ``top`` designs with sphere feet of ``radius`` [m]
    (the planar model has point feet): 3D lean minus planar lean, step-time difference."""
    path = work / f"crosscheck_robust_r{radius:g}.json"
    wall = None
    if not (reuse and path.is_file()):
        wall = _strider(["crosscheck", "--model", "3d", "--from", str(work / "robust"), "--top",
                         str(top), "--foot-radius", str(radius), "--json"], path)
    js = json.loads(path.read_text())
    rows = js["confirm"]["designs"]
    return {"foot_radius": radius, "wall_s": wall,
            "designs": [{"design_id": r["design_id"], "valid_3d": r["valid_3d"],
                         "lean_3d_minus_planar_deg": r["end_lean_deg_3d"]
                         - r["end_lean_deg_planar"],
                         "step_time_rel_diff": r["step_time_rel_diff"],
                         "stride_rel_diff": r["stride_rel_diff"]} for r in rows]}


def run(work: Path, steps: int, top: int, samples: int, reuse: bool) -> dict[str, Any]:
    """Steps 1-4 of the module docstring; the JSON document written to ``OUT``."""
    work.mkdir(parents=True, exist_ok=True)
    timings_path = work / "timings.json"
    timings = json.loads(timings_path.read_text()) if reuse and timings_path.is_file() else {}
    plan = [
        ("sweep", work / "sweep" / "manifest.json", None,
         ["sweep", "sweeps/valid_steps.toml", "--out", str(work / "sweep")]),
        ("refine", work / "refine.json", work / "refine.json",
         ["refine", "--from", str(work / "sweep"), "--top", str(top), "--method",
          "constrained", "--steps", str(steps), "--samples", str(samples), "--out",
          str(work / "refine"), "--json"]),
        ("robust", work / "robust.json", work / "robust.json",
         ["robust", str(work / "sweep"), "--top", str(top), "--samples", str(samples),
          "--out", str(work / "robust"), "--json"]),
        ("crosscheck_refine", work / "crosscheck_refine.json", work / "crosscheck_refine.json",
         ["crosscheck", "--model", "3d", "--from", str(work / "refine"), "--top", str(top),
          "--json"]),
        ("crosscheck_robust", work / "crosscheck_robust.json", work / "crosscheck_robust.json",
         ["crosscheck", "--model", "3d", "--from", str(work / "robust"), "--top", str(top),
          "--json"]),
    ]
    for name, done, stdout, args in plan:
        if reuse and done.is_file():
            print(f"reusing {done} ({timings.get(name)} s when made)", file=sys.stderr)
            timings.setdefault(name, None)
            continue
        again = {"sweep": ["--force-new"], "refine": ["--force"], "robust": ["--force"]}
        timings[name] = _strider(args + again.get(name, []), stdout)
        timings_path.write_text(json.dumps(timings, indent=2))

    refine = json.loads((work / "refine.json").read_text())
    sets = {}
    for name in ("refine", "robust"):
        js = json.loads((work / f"crosscheck_{name}.json").read_text())
        sets[name] = {"source": js["source"], "engine": js["engine"], "options": js["options"],
                      "summary": js["confirm"]["summary"], "designs": js["confirm"]["designs"],
                      "crosscheck_wall_s": js["wall_s"], "device": js["device"]}
    summary = {
        f"{name}_{key}": sets[name]["summary"][key]
        for name in sets for key in ("fraction_valid_3d", "fraction_confirmed",
                                     "max_step_time_rel_diff", "max_stride_rel_diff",
                                     "target_met")}
    for name, one in sets.items():
        rows = [r for r in one["designs"] if r["step_time_rel_diff"] is not None]
        summary[f"{name}_planar_valid"] = one["summary"]["planar_valid"]
        summary[f"{name}_both_valid"] = one["summary"]["both_valid"]
        for key, a, b, rel in (("lean_3d_minus_planar_deg", "end_lean_deg_3d",
                                "end_lean_deg_planar", False),
                               ("step_time_3d_over_planar_minus_1", "step_time_3d",
                                "step_time_planar", True),
                               ("stride_3d_over_planar_minus_1", "stride_3d",
                                "stride_planar", True)):
            d = [r[a] / r[b] - 1.0 if rel else r[a] - r[b] for r in rows]
            summary[f"{name}_{key}"] = [min(d), max(d)] if d else None
    return {
        "target": "fraction_confirmed >= 0.9: valid 3D step, |dT|/T and |ds|/s <= 0.05",
        "summary": summary,
        "sets": sets,
        "refine": {k: refine[k] for k in ("starts", "valid", "improved", "stops", "wall_s",
                                          "best", "per_start", "samples", "bounds")
                   if k in refine},
        "setup": {"top": top, "steps": steps, "samples": samples, "work": str(work)},
        "wall_s": timings,
        "machine": {"platform": "cpu", "processor": platform.processor() or platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--work", type=Path, default=Path("/tmp/c3d"))
    parser.add_argument("--steps", type=int, default=10,
                        help="value-and-gradient evaluations per refinement start")
    parser.add_argument("--top", type=int, default=20)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--reuse", action="store_true",
                        help="skip steps whose output is already in --work")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--note", default="", help="free text stored in the JSON")
    parser.add_argument("--radius-check", type=float, default=0.005, metavar="M",
                        help="also run the robust set's first 8 designs with this foot radius "
                        "(0: skip)")
    args = parser.parse_args()
    for name in ("steps", "top", "samples"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name} = {getattr(args, name)} is invalid; allowed: >= 1")
    doc = run(args.work, args.steps, args.top, args.samples, args.reuse)
    doc["note"] = args.note
    if args.radius_check:
        doc["diagnostic_foot_radius"] = radius_check(args.work, args.radius_check, 8, args.reuse)
    out = args.out or ROOT / "benchmarks" / "results" / f"{dt.date.today()}-cpu-confirm3d.json"
    out.write_text(json.dumps(doc, indent=1, default=str) + "\n")
    s = doc["summary"]
    for name in doc["sets"]:
        print(f"{name}: valid in 3D {s[f'{name}_fraction_valid_3d']}, confirmed "
              f"{s[f'{name}_fraction_confirmed']}, max |dT|/T "
              f"{s[f'{name}_max_step_time_rel_diff']}, max |ds|/s "
              f"{s[f'{name}_max_stride_rel_diff']}, target met {s[f'{name}_target_met']}")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
