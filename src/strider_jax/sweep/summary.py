"""What a sweep run reports: counts per failure code, throughput and the best designs."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:
    from strider_jax.sweep.estimate import Estimate

__all__ = ["SweepSummary", "COST_COLUMNS", "format_rows", "cost_weights_text"]

COST_COLUMNS = ("cost", "cost_ratio", "cost_velocity", "cost_cg", "cost_stride")


@dataclass(frozen=True)
class SweepSummary:
    """The outcome of :func:`~strider_jax.sweep.run_sweep` (whole directory + this run).

    Attributes:
        out_dir: the results directory.
        name: the sweep's name.
        spec_hash: hash of the spec and precision (the identity checked on resume).
        precision: ``"f32"`` or ``"f64"``.
        axes: swept parameter names.
        n_designs: designs in the spec (including any left out as invalid).
        chunk: designs per chunk.
        n_chunks: chunks in the sweep.
        chunks_done: finished chunks in the directory.
        rows: result rows in the directory.
        valid: rows that make a valid step (every ``margin_*`` > 0).
        invalid: designs left out as invalid (``[run] invalid = "skip"``).
        invalid_by: those per violated rule (``"c4 > l4"``).
        failures: rows per failure label.
        computed_chunks: chunks this process computed in this run.
        computed_designs: designs (ids) those chunks covered.
        elapsed_s: wall time of this run's chunk loop [s] (includes the first compile).
        designs_per_s: ``computed_designs / elapsed_s`` [1/s].
        best_trajectories: designs re-run for their trajectories in this run.
        best_trajectories_s: wall time of re-running the best designs for their
            trajectories (``[output] best``) [s]; 0 when not done in this run.
        total_s: wall time of the whole call [s]: checks, plan, the chunk loop, the best
            designs' trajectories and the final writes.
        complete: every chunk is done.
        interrupted: this run stopped early on Ctrl-C / SIGTERM.
        devices: the devices this process used.
        process_index: this process's id.
        process_count: processes in the run.
        compile_count: compilations of the sweep kernel in this process (1 expected).
        best: the best designs by cost (full rows), best first.
        estimate: the plan's size and expected time, said before the first chunk (a large
            plan or ``plan_only``; :mod:`strider_jax.sweep.estimate`), else None.
        plan_only: the run only planned (``--plan-only``): nothing computed or written.
    """

    out_dir: str
    name: str
    spec_hash: str
    precision: str
    axes: tuple[str, ...]
    n_designs: int
    chunk: int
    n_chunks: int
    chunks_done: int
    rows: int
    valid: int
    invalid: int
    invalid_by: dict[str, int]
    failures: dict[str, int]
    computed_chunks: int
    computed_designs: int
    elapsed_s: float
    designs_per_s: float
    complete: bool
    interrupted: bool
    devices: tuple[str, ...]
    process_index: int
    process_count: int
    compile_count: int
    best_trajectories: int = 0
    best_trajectories_s: float = 0.0
    total_s: float = 0.0
    best: pd.DataFrame = field(default_factory=pd.DataFrame, compare=False)
    estimate: Estimate | None = None
    plan_only: bool = False

    def best_records(self) -> list[dict[str, Any]]:
        """The best designs as ``[{design_id, <axes>, cost terms, failure}]``."""
        cols = ["design_id", *self.axes, *COST_COLUMNS, "valid", "failure"]
        if self.best.empty:
            return []
        frame = self.best[[c for c in cols if c in self.best]]
        return [{k: (v.item() if isinstance(v, np.generic) else
                     (str(v) if k == "failure" else bool(v) if k == "valid" else v))
                 for k, v in row.items()}
                for row in frame.to_dict("records")]

    def to_dict(self) -> dict[str, Any]:
        """JSON-able summary (``--json``)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "best"}
        out["estimate"] = self.estimate.to_dict() if self.estimate is not None else None
        out["axes"] = list(self.axes)
        out["devices"] = list(self.devices)
        out["best"] = self.best_records()
        return out

    def format(self) -> str:
        """Readable multi-line summary."""
        lines = []
        if self.plan_only and self.estimate is not None:
            lines.append(f"{self.name}: plan only, nothing computed or written: "
                         f"{self.estimate.size.text()}")
            lines.append(self.estimate.text())
            lines.append(f"{self.out_dir} holds {self.chunks_done}/{self.n_chunks} chunks; run "
                         "without --plan-only to compute the rest")
            return "\n".join(lines)
        state = "complete" if self.complete else (
            "interrupted" if self.interrupted else "incomplete")
        ok = self.failures.get("ok", 0)
        lines.append(f"{self.name}: {state}, {self.chunks_done}/{self.n_chunks} chunks; "
                     f"{self.valid} valid of {ok} ok of {self.rows} designs ({self.precision}) "
                     f"in {self.out_dir}")
        if self.computed_chunks:
            where = f", process {self.process_index}/{self.process_count}" \
                if self.process_count > 1 else ""
            lines.append(f"this run: {self.computed_designs} designs in {self.elapsed_s:.1f} s "
                         f"= {self.designs_per_s:.1f} designs/s on {len(self.devices)} "
                         f"device(s) [{self.devices[0] if self.devices else '-'}]{where}, "
                         "first compile included" + (" (in the pilot batch)" if self.estimate
                                                     and self.estimate.pilot else ""))
        if self.estimate is not None and self.estimate.expected_s is not None:
            lines.append(f"said before the run: {self.estimate.text()}")
        if self.total_s:
            parts = f"simulation {self.elapsed_s:.1f} s"
            if self.best_trajectories_s:
                parts += (f", trajectories of the best {self.best_trajectories} designs "
                          f"{self.best_trajectories_s:.1f} s")
            rest = max(self.total_s - self.elapsed_s - self.best_trajectories_s, 0.0)
            lines.append(f"total {self.total_s:.1f} s: {parts}, checks and writes {rest:.1f} s")
        if self.invalid:
            rules = ", ".join(f"{k}: {v}" for k, v in self.invalid_by.items())
            lines.append(f"left out as invalid: {self.invalid} ({rules})")
        counts = ", ".join(f"{k} {v}" for k, v in self.failures.items() if v)
        lines.append(f"failures: {counts or 'none yet'}")
        if not self.best.empty:
            lines.append(f"best {len(self.best)} by cost (valid steps first; "
                         f"{cost_weights_text(self.best)}):")
            lines.append(format_rows(self.best, ["design_id", *self.axes, *COST_COLUMNS,
                                                 "valid"]))
        if self.interrupted:
            lines.append("interrupted: run the same command again to compute the missing chunks")
        return "\n".join(lines)


def cost_weights_text(frame: pd.DataFrame) -> str:
    """``Table 1 cost, weights w1 = 1, w2 = 1, w3 = 1, w4 = 1`` from the table's ``w``
    columns (the weights of the ranking, shown wherever the cost ranks)."""
    weights = [c for c in ("w1", "w2", "w3", "w4") if c in frame and len(frame)]
    if not weights:
        return "Table 1 cost"
    return "Table 1 cost, weights " + ", ".join(f"{c} = {float(frame[c].iloc[0]):g}"
                                                 for c in weights)


def format_rows(frame: pd.DataFrame, columns: list[str]) -> str:
    """A compact fixed-width table of ``columns`` of ``frame``."""
    cols = [c for c in dict.fromkeys(columns) if c in frame]
    return frame[cols].to_string(index=False, float_format=lambda v: f"{v:.4g}")
