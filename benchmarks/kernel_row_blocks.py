"""The kernel engine's JAX programs (release states, metrics) in row blocks against the
whole batch in one call: designs/s end to end and whether a design's result depends on
its batch (issue 27; ``engines/kernel/engine.ROW_BLOCK``).

For each setting of ``ROW_BLOCK[target]`` (the engine's, and ``None``: one call for the
padded batch, the GPU's code before 2026-12-25), alternating, compile apart:

- ``designs_per_s``: :func:`~strider_jax.engines.kernel.engine.simulate_kernel` of ``n``
  paper-box designs, median of ``repeat`` calls;
- ``batch_dependent``: of the first 5 designs, how many get another result (any column,
  bit for bit) alone than in the batch of ``n``.

Usage (from the repository root; on a GPU the target is ``cuda``)::

    python -m benchmarks.kernel_row_blocks --n 1000000 --precision f32 --contact liftoff

Writes ``--out`` (default ``benchmarks/results/<date>-<target>-row-blocks.json``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.run import paper_box

RESULTS = Path(__file__).resolve().parent / "results"


def _columns(result: Any) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in result.to_dict().items()}


def measure(n: int, precision: str, contact: str, t_max: float, repeat: int
            ) -> dict[str, Any]:
    """Both settings of the target's row block, side by side (see the module's doc)."""
    import jax

    from strider_jax import Config, design_from_columns
    from strider_jax.engines.kernel import engine

    config = Config(precision=precision, contact=contact, t_max=t_max)
    target = engine.kernel_target()
    designs = design_from_columns(paper_box(n), n, dtype=config.dtype)
    few = jax.tree.map(lambda x: x[:5], designs)
    settings = {"blocks": engine.ROW_BLOCK[target], "whole": None}
    rows: dict[str, dict[str, Any]] = {}
    for name, block in settings.items():
        engine.ROW_BLOCK[target] = block
        t = time.perf_counter()
        every = _columns(engine.simulate_kernel(designs, config))
        alone = _columns(engine.simulate_kernel(few, config))
        differ = np.zeros(5, bool)
        for column, value in alone.items():
            differ |= value != every[column][:5]
        rows[name] = {"row_block": block, "first_call_s": time.perf_counter() - t,
                      "batch_dependent": int(differ.sum()), "times_s": []}
    for _ in range(repeat):
        for name, block in settings.items():
            engine.ROW_BLOCK[target] = block
            t = time.perf_counter()
            jax.block_until_ready(engine.simulate_kernel(designs, config))
            rows[name]["times_s"].append(time.perf_counter() - t)
    engine.ROW_BLOCK[target] = settings["blocks"]
    for row in rows.values():
        row["designs_per_s"] = n / float(np.median(row["times_s"]))
    return {"target": target, "device": str(jax.devices()[0].device_kind), "n": n,
            "precision": precision, "contact": contact, "t_max": t_max, "repeat": repeat,
            "settings": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100_000)
    parser.add_argument("--precision", default="f32")
    parser.add_argument("--contact", default="liftoff")
    parser.add_argument("--t-max", type=float, default=1.2)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    result = measure(args.n, args.precision, args.contact, args.t_max, args.repeat)
    result["date"] = dt.datetime.now(dt.UTC).isoformat(timespec="seconds")
    out = args.out or RESULTS / f"{dt.date.today()}-{result['target']}-row-blocks.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
