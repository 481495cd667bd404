"""3D confirmation of chosen designs: a refinement's or a sweep's best designs, release pose
included, in the 3D tripod with ground contact, against the planar lift-off model.

Sources (:func:`designs_from_dir`), tried in this order in ``DIR``:

* ``refine.parquet`` (``strider refine --out DIR``): the refined designs, the ``final_<p>``
  columns; ranked valid first (``valid`` column if present, else ``failure == ok``), then
  by ``robust_cost`` (if present) else ``final_cost``;
* ``robust.parquet`` (``strider robust --out DIR``): its designs, ranked valid first, then
  by ``robust_cost``;
* ``front.parquet`` (``strider front --out DIR``): the front's designs in its order, with
  the sweep's settings from ``front.json``;
* a sweep results directory: :func:`strider_jax.sweep.top_designs` (valid steps first,
  then by cost), simulated with the sweep's dt, t_max, contact and control hold.

Every design parameter is read from the table, so the release pose (``shank_angle0_deg``,
``cg_offset``, ``phi0``) is the design's own: the 3D model is built in the planar model's
start pose (:func:`strider_jax.crosscheck.planar.start_angles`) and released from it.

A design **steps validly in 3D** when the 3D step is ``ok`` (touchdown ahead of the stance
line within ``t_max``, not a fall), ``|end_lean_deg| <= max_end_lean_deg`` and the swing
foot's highest point ``max_clearance >= min_clearance`` (the design's own limits, as in
the planar ``margin_upright`` and ``margin_clearance``). Per design the report gives the
3D and planar step time ``T``, stride ``s`` and landing lean, and the relative differences
``|T_3d - T_2d| / T_2d`` and ``|s_3d - s_2d| / |s_2d|`` where both step.

A design is **confirmed** when it steps validly in 3D and both relative differences are
``<= rel_tol`` (default 0.05); the issue-15 target is ``fraction_confirmed >= 0.9`` over
the top 20 (``target_met``). ``reason_3d`` says why a design is not confirmed: the 3D
failure code (``fell``, ``landed_behind``, ...), else the first 3D margin that is
``< 0`` (``margin_upright``, ``margin_clearance``), else ``planar_invalid`` or the
quantity off by more than ``rel_tol`` (``step_time``, ``stride``); ``None`` when confirmed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from strider_jax.core.config import is_integer, is_real

__all__ = ["designs_from_dir", "design_from_frame", "confirm_3d", "crosscheck_from_dir"]


REL_TOL = 0.05
"""Default relative tolerance of a 3D confirmation on step time and stride."""


def design_from_frame(frame: Any, prefix: str = "", base: Any = None, dtype: Any = None) -> Any:
    """A batch of designs from a table with one column per flat parameter name.

    Args:
        frame: pandas DataFrame; column ``prefix + name`` for each parameter given.
        prefix: ``"final_"`` for a refinement table, ``""`` for a sweep or robust table.
        base: single design for parameters without a column (default: the paper's).
        dtype: floating dtype.

    Inertias as :func:`strider_jax.core.design.design_from_rows` (an ``I_i`` column is a
    given inertia only where it differs from the rod formula).
    """
    from strider_jax.core.design import PARAM_NAMES, design_from_rows

    cols = {name: frame[prefix + name] for name in PARAM_NAMES if prefix + name in frame}
    return design_from_rows(cols, base=base, dtype=dtype)


def _rank(frame: Any, cost: str) -> Any:
    if "valid" in frame:
        good = frame["valid"].astype(bool)
    elif "failure" in frame:
        good = frame["failure"].astype(str) == "ok"
    else:
        good = np.ones(len(frame), bool)
    order = frame.assign(_bad=~np.asarray(good), _cost=frame[cost].astype(float))
    return order.sort_values(["_bad", "_cost"], kind="stable").drop(columns=["_bad", "_cost"])


def designs_from_dir(source: str | Path, top: int = 20) -> tuple[Any, np.ndarray, dict, str]:
    """The ``top`` best designs of a refinement, robustness or sweep directory.

    Returns:
        ``(Design (N,), design_id (N,), {config key: value} of the source, kind)`` with
        ``kind`` one of ``refine``, ``front``, ``robust``, ``sweep``.

    Raises:
        ValueError: ``top < 1``, no such directory, or nothing readable in it.
    """

    import pandas as pd

    if not (is_integer(top) and top >= 1):
        raise ValueError(f"--top = {top!r} is invalid; allowed: int >= 1")
    path = Path(source)
    if not path.is_dir():
        raise ValueError(f"--from {str(source)!r}: no such directory")
    from strider_jax.refine.files import TABLE_FILE, read_settings

    config = read_settings(path)
    if (path / TABLE_FILE).is_file():
        frame = pd.read_parquet(path / TABLE_FILE)
        cost = "final_robust_cost" if "final_robust_cost" in frame else "final_cost"
        if "valid" not in frame and "final_valid" in frame:
            frame = frame.assign(valid=frame["final_valid"])
        elif "valid" not in frame and "failure" in frame:
            frame = frame.assign(valid=frame["failure"].astype(str) == "ok")
        rows = _rank(frame, cost).head(top)
        ids = rows.get("design_id", rows.index).to_numpy()
        return design_from_frame(rows, "final_"), np.asarray(ids), config, "refine"
    if (path / "front.parquet").is_file():
        import json

        front_meta = path / "front.json"  # analysis/front.FRONT_META
        if front_meta.is_file():
            config = dict(json.loads(front_meta.read_text()).get("config", {}))
        rows = pd.read_parquet(path / "front.parquet").head(top)
        return design_from_frame(rows), rows["design_id"].to_numpy(), config, "front"
    if (path / "robust.parquet").is_file():
        frame = pd.read_parquet(path / "robust.parquet")
        rows = _rank(frame, "robust_cost").head(top)
        return design_from_frame(rows), rows["design_id"].to_numpy(), config, "robust"
    from strider_jax.sweep.results import sweep_settings, top_designs

    try:
        rows = top_designs(path, top, by="cost", ok_only=True)
        config = sweep_settings(path)
    except (ValueError, FileNotFoundError, OSError) as err:
        raise ValueError(f"--from {str(source)!r}: not a refinement, robustness or sweep "
                         f"directory ({err})") from None
    if not len(rows):
        raise ValueError(f"--from {str(source)!r}: the sweep has no successful design")
    return design_from_frame(rows), rows["design_id"].to_numpy(), config, "sweep"


def _rel(a: float, b: float) -> float:
    return abs(a - b) / abs(b) if math.isfinite(a) and math.isfinite(b) and b != 0 else math.nan


def confirm_3d(report: Any, design_id: Any = None, rel_tol: float = REL_TOL,
               target_fraction: float = 0.9) -> dict[str, Any]:
    """Per design and in summary: 3D validity and the 3D step against the planar one.

    Args:
        report: a :class:`~strider_jax.crosscheck.tripod.TripodCrosscheck`.
        design_id: ids of the designs (default 0..N-1).
        rel_tol: largest relative step-time and stride difference of a confirmed design,
            in (0, 1].
        target_fraction: ``target_met`` is ``fraction_confirmed >= target_fraction``,
            in (0, 1].

    Returns:
        ``{"designs": [...], "summary": {...}}``: per design ``valid_3d``, ``stepped_3d``,
        ``failure_3d``, 3D and planar ``step_time``, ``stride``, ``end_lean_deg``,
        ``max_clearance``, the planar ``valid`` and the relative differences
        ``step_time_rel_diff``, ``stride_rel_diff``; the summary holds ``designs``,
        ``valid_3d`` (count), ``fraction_valid_3d``, ``planar_valid``, ``both_valid``,
        ``max_step_time_rel_diff``, ``max_stride_rel_diff`` and ``max_end_lean_diff_deg``
        (over designs stepping in both models; None where there is none). Added (module
        docstring): per design ``margin_upright_3d`` [deg], ``margin_clearance_3d`` [m],
        ``confirmed`` and ``reason_3d``; in the summary ``rel_tol``, ``target_fraction``,
        ``confirmed`` (count), ``fraction_confirmed``, ``target_met``, ``failures_3d``
        (count per 3D failure code) and ``reasons`` (count per ``reason_3d``).

    Raises:
        ValueError: ``rel_tol`` or ``target_fraction`` outside (0, 1], or ``design_id`` not
            one id for each of the report's designs.
    """
    from strider_jax.core.failure import Failure
    from strider_jax.core.names import design_ids

    _check_fractions(rel_tol=rel_tol, target_fraction=target_fraction)

    planar = report.planar
    n = len(report.steps)
    ids = design_ids(design_id, n)
    limits_lean = np.broadcast_to(np.asarray(report.design.max_end_lean_deg, float), (n,))
    limits_clear = np.broadcast_to(np.asarray(report.design.min_clearance, float), (n,))
    pf = np.asarray(planar.failure, int)
    p_valid = (np.asarray(planar.valid, bool) if hasattr(planar, "valid")
               else pf == int(Failure.OK))
    rows, dt, ds, dl = [], [], [], []
    for b, st in enumerate(report.steps):
        m_up = float(limits_lean[b] - abs(st.end_lean_deg))
        m_clear = float(st.max_clearance - limits_clear[b])
        valid3 = bool(st.stepped and m_up >= 0.0 and m_clear >= 0.0)
        p = {k: float(np.asarray(getattr(planar, k))[b])
             for k in ("step_time", "stride", "end_lean_deg", "max_clearance", "cost")}
        both = st.stepped and pf[b] == int(Failure.OK)
        row = {
            "design_id": int(ids[b]), "valid_3d": valid3, "stepped_3d": bool(st.stepped),
            "failure_3d": Failure(st.failure).label, "step_time_3d": st.step_time,
            "stride_3d": st.stride, "end_lean_deg_3d": st.end_lean_deg,
            "max_clearance_3d": st.max_clearance, "cost_3d": st.cost,
            "planar_valid": bool(p_valid[b]), "planar_failure": Failure(int(pf[b])).label,
            **{f"{k}_planar": v for k, v in p.items()},
            "step_time_rel_diff": _rel(st.step_time, p["step_time"]) if both else math.nan,
            "stride_rel_diff": _rel(st.stride, p["stride"]) if both else math.nan,
            "margin_upright_3d": m_up, "margin_clearance_3d": m_clear,
            "stability_margin_3d": float(getattr(st, "stability_margin", math.nan)),
            "stability_margin_planar": (float(np.asarray(planar.stability_margin)[b])
                                        if hasattr(planar, "stability_margin") else math.nan),
        }
        row["reason_3d"] = _reason(row, rel_tol)
        row["confirmed"] = row["reason_3d"] is None
        if both:
            dt.append(row["step_time_rel_diff"])
            ds.append(row["stride_rel_diff"])
            dl.append(abs(st.end_lean_deg - p["end_lean_deg"]))
        rows.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                     for k, v in row.items()})
    valid3 = np.array([r["valid_3d"] for r in rows], bool)
    summary = {
        "designs": n, "valid_3d": int(valid3.sum()),
        "fraction_valid_3d": float(valid3.mean()) if n else None,
        "planar_valid": int(p_valid.sum()), "both_valid": int((valid3 & p_valid).sum()),
        "max_step_time_rel_diff": float(np.nanmax(dt)) if dt else None,
        "max_stride_rel_diff": float(np.nanmax(ds)) if ds else None,
        "max_end_lean_diff_deg": float(np.nanmax(dl)) if dl else None,
        "min_stability_margin_3d": _nanmin(r["stability_margin_3d"] for r in rows),
        "min_stability_margin_planar": _nanmin(r["stability_margin_planar"] for r in rows),
    }
    confirmed = np.array([r["confirmed"] for r in rows], bool)
    fraction = float(confirmed.mean()) if n else None
    summary.update({
        "rel_tol": float(rel_tol), "target_fraction": float(target_fraction),
        "confirmed": int(confirmed.sum()), "fraction_confirmed": fraction,
        "target_met": bool(fraction is not None and fraction >= target_fraction),
        "failures_3d": _counts(r["failure_3d"] for r in rows),
        "reasons": _counts(r["reason_3d"] for r in rows if r["reason_3d"] is not None),
    })
    return {"designs": rows, "summary": summary}


def _nanmin(values: Any) -> float | None:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(min(finite)) if finite else None


def _check_fractions(**values: Any) -> None:
    for name, value in values.items():
        if not (is_real(value) and 0.0 < value <= 1.0):
            raise ValueError(f"{name} = {value!r} is invalid; allowed: 0 < {name} <= 1")


def _counts(labels: Any) -> dict[str, int]:
    out: dict[str, int] = {}
    for label in labels:
        out[label] = out.get(label, 0) + 1
    return out


def _reason(row: Mapping[str, Any], rel_tol: float) -> str | None:
    """Why a design is not confirmed (module docstring), None when it is."""
    if not row["stepped_3d"]:
        return row["failure_3d"]
    for name in ("margin_upright", "margin_clearance"):
        if not row[f"{name}_3d"] >= 0.0:
            return name
    if not row["planar_valid"]:
        return "planar_invalid"
    for name in ("step_time", "stride"):
        d = row[f"{name}_rel_diff"]
        if not (d is not None and math.isfinite(d) and d <= rel_tol):
            return name
    return None


def crosscheck_from_dir(source: str | Path, top: int, options: Any, engine: str = "c",
                        settings: Mapping[str, Any] | None = None,
                        rel_tol: float = REL_TOL) -> dict[str, Any]:
    """``strider crosscheck --model 3d --from DIR``: the 3D check of a directory's designs.

    Args:
        source: refinement, robustness or sweep directory (:func:`designs_from_dir`).
        top: how many of its best designs.
        options: :class:`~strider_jax.crosscheck.mjcf_tripod.TripodOptions`.
        engine: ``c``, ``mjx64`` or ``mjx32`` (:func:`~.tripod.crosscheck_tripod`).
        settings: flat ``NAME=VALUE`` overrides of the planar config (``--set``); they win
            over the source's own settings.
        rel_tol: :func:`confirm_3d`'s tolerance on the step-time and stride differences.

    Returns:
        :meth:`TripodCrosscheck.to_json` with ``confirm`` (:func:`confirm_3d`) and
        ``source`` ``{path, kind}`` added; ``designs[i].design_id`` are the source's ids.
    """
    from strider_jax.core.settings import design_and_config
    from strider_jax.crosscheck.tripod import crosscheck_tripod

    _check_fractions(rel_tol=rel_tol)
    design, ids, source_config, kind = designs_from_dir(source, top)
    _, config = design_and_config({**source_config, **dict(settings or {})})
    report = crosscheck_tripod(design.astype(config.dtype), options, engine=engine,
                               planar_config=config)
    js = report.to_json(ids)
    js["confirm"] = confirm_3d(report, ids, rel_tol=rel_tol)
    js["source"] = {"path": str(source), "kind": kind, "contact": config.contact.value}
    return js
