"""The straight gait's step-to-step map of every design of a front or sweep directory whose
first 3D step settles on a triangle the next step can use (with the ideal reset: the map
does not involve the reset): eigenvalue moduli of the forward-difference Jacobian at the
last Newton iterate evaluated, the fixed-point residual, the wall time. Writes one JSON.

    PYTHONPATH=src python benchmarks/walk_maps.py results/valid_region/front \\
        benchmarks/results/<date>-cpu-walk-maps.json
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
from strider_jax.crosscheck.walk import WalkOptions, step_map, walk  # noqa: E402


def main(source: str, out: str) -> None:
    import pandas as pd

    table = Path(source) / "front.parquet"
    n = len(pd.read_parquet(table)) if table.is_file() else 100000
    design, ids, _, _ = designs_from_dir(source, top=n)
    options = WalkOptions(reset="ideal")
    load_start = os.getloadavg()
    t0 = time.perf_counter()
    maps, skipped = [], 0
    for b, single in zip(ids, split_designs(design), strict=True):
        if walk(single, steps=1, options=options).steps_taken < 1:
            skipped += 1
            continue
        t1 = time.perf_counter()
        m = step_map(single, options)
        maps.append({"design_id": int(b), "wall_s": time.perf_counter() - t1, **m.to_json()})
        print(json.dumps(_plain({k: maps[-1][k] for k in ("design_id", "failure",
                                                           "max_abs_eigenvalue", "wall_s")})),
              flush=True)
    tops = np.array([m["max_abs_eigenvalue"] for m in maps], float)
    result = {
        "command": "PYTHONPATH=src python benchmarks/walk_maps.py " + " ".join(sys.argv[1:]),
        "source": source, "designs": len(ids), "not_mapped": skipped, "mapped": len(maps),
        "failures": {f: sum(m["failure"] == f for m in maps) for f in
                     sorted({m["failure"] for m in maps})},
        "self_correcting": int(sum(bool(m["self_correcting"]) for m in maps)),
        "max_abs_eigenvalue": {"min": float(np.nanmin(tops)) if len(tops) else None,
                               "median": float(np.nanmedian(tops)) if len(tops) else None,
                               "max": float(np.nanmax(tops)) if len(tops) else None,
                               "below_1": int((tops < 1.0).sum())},
        "settings": "step_map(design, WalkOptions(reset='ideal')): h 2 mm, 4 Newton "
        "iterations, tol 0.1 mm; the walk's defaults (dt 0.5 ms, settle <= 8 s)",
        "total_wall_s": time.perf_counter() - t0,
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "load_avg_start": load_start, "load_avg_end": os.getloadavg()},
        "maps": maps,
    }
    with open(out, "w") as fh:
        json.dump(_plain(result), fh, indent=2)
    print("wrote", out)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
