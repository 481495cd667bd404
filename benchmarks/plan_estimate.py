"""How honest is a large plan's expected time? Run a large sweep for a while and compare.

``strider sweep`` on a large plan (:func:`strider_jax.sweep.estimate.is_large`) says its
expected time before the first chunk, from a pilot batch of its own designs. This starts
such a run (into a temporary folder), stops it with SIGINT after ``--seconds``, and
compares the estimate's designs/s with the rate the run then kept after its first chunk
(from its run record), in one process at the same load.

    python benchmarks/plan_estimate.py [SPEC.toml] [--seconds 60] [--json OUT.json]

Without SPEC: 2e6 random designs of l3, l4, k (lift-off contact, f64), a plan whose
chunks all cost about the same, so that the first minute stands for the whole run.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

SPEC = """name = "plan_estimate"
[settings]
precision = "f64"
[sample]
method = "random"
n = 2000000
seed = 1
[sample.params]
l3 = [0.5, 1.5]
l4 = [0.8, 1.5]
k = [1.0, 10.0]
[run]
invalid = "skip"
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("spec", nargs="?", help="a large sweep spec (default: built in)")
    parser.add_argument("--seconds", type=float, default=60.0, help="run time before SIGINT")
    parser.add_argument("--json", metavar="OUT.json", help="also write the result here")
    args = parser.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)
    from strider_jax.sweep import load_spec, parse_spec, run_sweep
    from strider_jax.sweep.results import runs

    spec = load_spec(args.spec) if args.spec else parse_spec(SPEC)
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "sweep"
        timer = threading.Timer(args.seconds, os.kill, (os.getpid(), signal.SIGINT))
        timer.start()
        t0 = time.perf_counter()
        try:
            summary = run_sweep(spec, out, quiet=True)
        finally:
            timer.cancel()
        wall = time.perf_counter() - t0
        record = runs(out)[-1]
    if summary.estimate is None or summary.estimate.pilot is None:
        raise SystemExit(f"no estimate: the plan is not large ({summary.n_designs} designs)")
    est = summary.estimate.to_dict()
    chunk, first = record["chunk"], record["first_chunk_s"]
    kept = record["designs_computed"] - chunk
    steady = kept / (record["elapsed_s"] - first) if kept > 0 else None
    result = {
        "spec": args.spec or "built-in 2e6 random designs (lift-off, f64)",
        "device": summary.devices, "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "loadavg_before": load_before, "loadavg_after": os.getloadavg(),
        "estimate": est, "run": {"seconds": wall, "designs": record["designs_computed"],
                                 "chunks": record["chunks_computed"], "first_chunk_s": first,
                                 "steady_designs_per_s": steady},
        "estimate_over_steady": est["designs_per_s"] / steady if steady else None,
    }
    print(json.dumps(result, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
