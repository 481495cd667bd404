"""Tables of a refinement: one row per start, and the convergence log in long form."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from strider_jax.core.design import PARAM_NAMES
from strider_jax.core.failure import Failure
from strider_jax.refine.loop import Run
from strider_jax.refine.objective import COST_TERMS
from strider_jax.refine.refinement import Refinement
from strider_jax.refine.stop import COST, Stop

__all__ = [
    "best_record",
    "convergence_frame",
    "refinement_summary",
    "refinement_table",
    "start_final_columns",
    "step_start_columns",
]


def start_final_columns(start: Any, final: Any, start_result: Any, final_result: Any,
                        design_id: Any | None = None) -> dict[str, Any]:
    """The leading columns of every refinement table, one row per start, in this order:
    ``start_id``, ``design_id`` (default ``start_id``), ``start_<p>`` then ``final_<p>`` for
    every parameter, ``start_<c>`` and ``final_<c>`` for the cost and each term, then
    ``start_failure`` and ``failure`` (categoricals of labels).

    Args:
        start, final: the start and returned designs (N,).
        start_result, final_result: their results (fields ``COST_TERMS`` and ``failure``,
            each (N,)), e.g. :class:`~strider_jax.core.types.StepResult`.
        design_id: (N,) ids of the starts in their source, or None.
    """
    from strider_jax.core.design import design_to_columns
    from strider_jax.tables.frames import failure_categorical

    n = len(np.asarray(start_result.failure))
    data: dict[str, Any] = {"start_id": np.arange(n, dtype=np.int64)}
    data["design_id"] = (np.arange(n) if design_id is None else np.asarray(design_id)).astype(
        np.int64)
    start_cols = design_to_columns(start)
    final_cols = design_to_columns(final)
    for name in PARAM_NAMES:
        data[f"start_{name}"] = np.asarray(start_cols[name], float)
    for name in PARAM_NAMES:
        data[f"final_{name}"] = np.asarray(final_cols[name], float)
    for name in COST_TERMS:
        data[f"start_{name}"] = np.asarray(getattr(start_result, name), float)
        data[f"final_{name}"] = np.asarray(getattr(final_result, name), float)
    data["start_failure"] = failure_categorical(np.asarray(start_result.failure))
    data["failure"] = failure_categorical(np.asarray(final_result.failure))
    return data


def stop_categorical(labels: Any, stops: Sequence[Stop]) -> Any:
    """Stop labels (N,) -> categorical over the labels of ``stops`` (a method's members of
    :class:`~strider_jax.refine.stop.Stop`, :data:`~strider_jax.refine.stop.COST` or
    :data:`~strider_jax.refine.stop.CONSTRAINED`)."""
    import pandas as pd

    categories = [s.label for s in stops]
    return pd.Categorical(list(labels), categories=categories)


def best_flag(n: int, best: int | None) -> np.ndarray:
    """The ``best`` column: True at row ``best`` only (all False when None)."""
    flag = np.zeros(n, bool)
    if best is not None:
        flag[best] = True
    return flag


def step_start_columns(steps: int, starts: int) -> dict[str, np.ndarray]:
    """The ``step`` and ``start_id`` columns of a convergence log in long form, rows
    ordered step-major (``(steps, starts)`` arrays ravel into the same order)."""
    return {"step": np.repeat(np.arange(steps), starts).astype(np.int64),
            "start_id": np.tile(np.arange(starts), steps).astype(np.int64)}


def best_record(row: Any, names: Any) -> dict[str, Any]:
    """The JSON ``best`` keys every refinement shares, from one table row: ``start_id``,
    ``design_id``, ``cost``, ``start_cost``, ``terms``, ``design`` and ``start_design``
    (the parameters ``names``), ``iterations``, ``pg_norm``, ``stop`` and ``failure``."""
    return {
        "start_id": int(row["start_id"]),
        "design_id": int(row["design_id"]),
        "cost": float(row["final_cost"]),
        "start_cost": float(row["start_cost"]),
        "terms": {t: float(row[f"final_{t}"]) for t in COST_TERMS[1:]},
        "design": {n: float(row[f"final_{n}"]) for n in names},
        "start_design": {n: float(row[f"start_{n}"]) for n in names},
        "iterations": int(row["iterations"]),
        "pg_norm": float(row["pg_norm"]),
        "stop": str(row["stop"]),
        "failure": str(row["failure"]),
    }


def refinement_table(ref: Refinement, design_id: Any | None = None) -> Any:
    """One row per start: start and final design, cost terms before and after, outcome.

    Columns: ``start_id``, ``design_id``, ``start_<p>`` and ``final_<p>`` for every
    parameter, ``start_<c>`` and ``final_<c>`` for the cost and its terms, ``start_failure``
    and ``failure`` (categoricals of labels), ``iterations``, ``pg_norm`` (normalised
    coordinates), ``stop`` (categorical of :class:`Stop` labels), ``projected``,
    ``start_valid`` and ``valid`` (a valid step, every margin > 0), ``improved`` (final
    cost strictly lower, both ok, and valid where the start was) and ``best``.
    """
    import pandas as pd

    run = ref.run
    n = len(run.value)
    data = start_final_columns(ref.start, ref.final, run.result0, run.result, design_id)
    data["start_valid"] = valid0 = np.asarray(run.result0.valid, bool)
    data["valid"] = valid1 = np.asarray(run.result.valid, bool)
    data["iterations"] = run.iterations.astype(np.int64)
    data["pg_norm"] = run.pg_norm.astype(float)
    data["stop"] = stop_categorical([Stop(int(s)).label for s in run.stop], COST)
    data["projected"] = np.asarray(ref.projected, bool)
    ok0 = np.asarray(run.result0.failure) == int(Failure.OK)
    ok1 = np.asarray(run.result.failure) == int(Failure.OK)
    data["improved"] = (ok0 & ok1 & (valid1 | ~valid0)
                        & (data["final_cost"] < data["start_cost"]))
    data["best"] = best_flag(n, ref.best)
    return pd.DataFrame(data)


def convergence_frame(run: Run) -> Any:
    """The convergence log in long form: one row per (step, start).

    Columns: ``step`` (0 = start), ``start_id``, ``value`` (F at the accepted point),
    ``best_value``, ``pg_norm``, ``alpha``, ``accepted``, ``trial_value``,
    ``trial_failure`` (label) and ``trial_valid`` of the point evaluated at that step (a
    start that makes a valid step rejects an ok trial that does not: ``trial_failure``
    ``ok``, ``trial_valid`` False).
    """
    import pandas as pd

    from strider_jax.tables.frames import failure_categorical

    h = run.history
    return pd.DataFrame({
        **step_start_columns(*h["value"].shape),
        "value": h["value"].ravel().astype(float),
        "best_value": h["best_value"].ravel().astype(float),
        "pg_norm": h["pg_norm"].ravel().astype(float),
        "alpha": h["alpha"].ravel().astype(float),
        "accepted": h["accepted"].ravel().astype(bool),
        "trial_value": h["trial_value"].ravel().astype(float),
        "trial_failure": failure_categorical(h["failure"].ravel()),
        "trial_valid": h["valid"].ravel().astype(bool),
    })


def refinement_summary(ref: Refinement, table: Any) -> dict[str, Any]:
    """A JSON-able summary of a refinement and its :func:`refinement_table`.

    Returns:
        ``{"params", "bounds", "starts", "ok_starts", "valid_starts", "valid", "improved",
        "best"}`` (``valid``: final designs that make a valid step); ``best`` is None when
        no start ends ok, else the winning start's ids, cost before and after, cost terms,
        free parameters before and after, iterations, ``pg_norm``, ``stop`` and ``valid``.
    """
    box = ref.run.box
    summary: dict[str, Any] = {
        "params": list(box.names),
        "bounds": box.bounds(),
        "starts": int(len(table)),
        "ok_starts": int((table["start_failure"] == "ok").sum()),
        "valid_starts": int(table["start_valid"].sum()),
        "valid": int(table["valid"].sum()),
        "improved": int(table["improved"].sum()),
        "best": None,
    }
    if ref.best is not None:
        # Refinement.best is an ok start, so its failure label is "ok"
        row = table.iloc[ref.best]
        summary["best"] = {**best_record(row, box.names), "valid": bool(row["valid"])}
    return summary
