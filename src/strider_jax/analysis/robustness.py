"""The robustness study, above the sweep: ``p_valid`` and ``robust_cost``
(:mod:`strider_jax.robust.objective`) of a table's or a sweep's best designs as a table,
written to and read from a folder (``strider robust``), and its records for ``--json``.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.core.config import Config, check_count
from strider_jax.core.design import PARAM_NAMES, Design, design_from_rows
from strider_jax.core.names import MARGIN_NAMES, design_ids
from strider_jax.robust.objective import DEFAULT_SAMPLES, RobustResult, evaluate_robust
from strider_jax.robust.perturb import check_samples
from strider_jax.robust.settings import check_cvar, check_weight
from strider_jax.robust.tolerances import Tolerances

__all__ = [
    "RESULT_NAME",
    "META_NAME",
    "robust_frame",
    "best_designs",
    "robust_designs",
    "robust_designs_of_sweep",
    "write_robust",
    "check_out",
    "result_attrs",
    "load_robust",
    "records",
]


RESULT_NAME = "robust.parquet"
META_NAME = "robust.json"


def robust_frame(design: Design, result: RobustResult,
                 design_id: Sequence[int] | None = None) -> pd.DataFrame:
    """One row per design: ``design_id``, its parameters, ``p_valid``, ``robust_cost``,
    ``mean_cost``, ``penalty``, the nominal ``cost``/``valid``/``failure``, and for each
    margin ``<margin>`` (nominal), ``<margin>_min``, ``<margin>_mean`` and ``<margin>_p``.
    """
    from strider_jax.core.design import design_to_columns
    from strider_jax.tables.frames import failure_categorical

    params = {k: np.atleast_1d(v) for k, v in design_to_columns(design).items()}
    n = len(result.p_valid)
    data: dict[str, Any] = {"design_id": design_ids(design_id, n)}
    data.update({name: params[name] for name in PARAM_NAMES})
    data.update({"p_valid": result.p_valid, "robust_cost": result.robust_cost,
                 "mean_cost": result.mean_cost, "penalty": result.penalty,
                 "cost": np.asarray(result.nominal.cost, dtype=float),
                 "valid": np.asarray(result.nominal.valid, dtype=bool),
                 "failure": failure_categorical(np.asarray(result.nominal.failure))})
    for name, stats in result.margin_summary().items():
        data[name] = stats["nominal"]
        for key in ("min", "mean", "p"):
            data[f"{name}_{key}"] = stats[key]
    frame = pd.DataFrame(data)
    frame.attrs.update(samples=result.samples, seed=result.seed, cvar_alpha=result.cvar_alpha,
                       tolerances=result.tolerances.to_dict())
    return frame


def best_designs(frame: pd.DataFrame, n: int) -> pd.DataFrame:
    """The ``n`` best rows of a results table (:func:`strider_jax.tables.frames.best_rows`: valid
    steps first, then by cost; failed steps never).

    Raises:
        ValueError: ``n < 1``.
    """
    from strider_jax.tables.frames import best_rows

    return best_rows(frame, check_count(n, "top")).reset_index(drop=True)


def robust_designs(frame: pd.DataFrame, config: Config, top: int = 10,
                   samples: int = DEFAULT_SAMPLES, seed: int = 0, cvar_alpha: float = 1.0,
                   tolerances: Tolerances | None = None, weight: float = 1.0) -> pd.DataFrame:
    """Robustness of the ``top`` best designs of a results table (see :func:`best_designs`).

    Returns:
        :func:`robust_frame` of those designs, most robust first (valid nominal designs
        first, then by ``robust_cost``); ``attrs`` hold ``samples``, ``seed``,
        ``cvar_alpha``, ``tolerances`` and ``contact``. Empty if no design succeeded.

    Raises:
        ValueError: a bad argument, before anything compiles.
    """
    check_samples(samples)
    check_cvar(cvar_alpha)
    check_weight(weight)
    rows = best_designs(frame, top)
    tolerances = Tolerances() if tolerances is None else tolerances
    if not len(rows):
        empty = pd.DataFrame(columns=["design_id", "p_valid", "robust_cost"])
        empty.attrs.update(samples=samples, seed=seed, cvar_alpha=cvar_alpha,
                           tolerances=tolerances.to_dict(), contact=config.contact.value)
        return empty
    # a table's inertias are resolved: design_from_rows takes one as given only where it
    # is not the rod formula's, so that each perturbed copy's rod inertia follows its own
    # length and mass (docs/robustness.md)
    design = design_from_rows(rows, dtype=config.dtype)
    result = evaluate_robust(design, tolerances, samples, seed, config, cvar_alpha, weight)
    out = robust_frame(design, result, rows["design_id"].to_numpy())
    out = out.sort_values(["valid", "robust_cost"], ascending=[False, True], kind="stable")
    out = out.reset_index(drop=True)
    out.attrs.update(result_attrs(result), contact=config.contact.value)
    return out


def robust_designs_of_sweep(directory: str | Path, top: int = 10,
                            samples: int = DEFAULT_SAMPLES, seed: int = 0,
                            cvar_alpha: float = 1.0, tolerances: Tolerances | None = None,
                            weight: float = 1.0) -> pd.DataFrame:
    """:func:`robust_designs` of a sweep directory, in the sweep's config (contact mode).

    The tolerances default to the sweep spec's ``[tolerances]`` table, else
    :class:`Tolerances`; ``attrs`` also hold ``source`` (the directory) and, first,
    ``partial``, ``note`` and ``missing_chunks`` (:func:`strider_jax.sweep.completeness`: a
    partial sweep's best of what is there).

    Raises:
        ValueError: a bad argument (before anything compiles), not a sweep directory, or a
            sweep without a successful design.
    """
    from strider_jax import sweep
    from strider_jax.analysis.studies import sweep_config

    check_samples(samples)
    check_cvar(cvar_alpha)
    check_weight(weight)
    check_count(top, "top")
    directory = Path(directory)
    manifest = sweep.load_manifest(directory)
    if tolerances is None:
        tolerances = spec_tolerances(directory) or Tolerances()
    frame = robust_designs(sweep.load(directory), sweep_config(manifest), top, samples, seed,
                           cvar_alpha, tolerances, weight)
    if not len(frame):
        raise ValueError(f"sweep {str(directory)!r} has no successful design to perturb")
    part = sweep.completeness(directory, manifest)
    frame.attrs = {"partial": not part.complete, "note": part.note(),
                   "missing_chunks": list(part.missing), **frame.attrs,
                   "source": str(directory)}
    return frame


def result_attrs(result: RobustResult) -> dict[str, Any]:
    """The settings of a robustness evaluation, JSON-ready."""
    return {"samples": result.samples, "seed": result.seed, "cvar_alpha": result.cvar_alpha,
            "tolerances": result.tolerances.to_dict()}


def spec_tolerances(directory: str | Path) -> Tolerances | None:
    """The `[tolerances]` of the sweep spec in ``directory`` (None without one)."""
    directory = Path(directory)
    spec_file = directory / "spec.toml"
    if not spec_file.is_file():
        return None
    from strider_jax.sweep.spec import load_spec

    return load_spec(spec_file).tolerances


def check_out(out: str | Path, force: bool = False) -> Path:
    """The output directory of :func:`write_robust`, checked before any work.

    Raises:
        ValueError: ``out`` exists and ``force`` is False, or is a file.
    """
    out = Path(out)
    if out.exists() and not force:
        raise ValueError(f"--out {str(out)!r} exists; pass --force to overwrite it")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} is a file, not a directory")
    return out


def write_robust(frame: pd.DataFrame, out: str | Path, force: bool = False) -> Path:
    """Write ``robust.parquet`` (the table) and ``robust.json`` (its settings) to ``out``.

    Returns:
        The Parquet path.

    Raises:
        ValueError: see :func:`check_out`.
    """
    out = check_out(out, force)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULT_NAME
    table = frame.copy()
    table.attrs = {}
    table.to_parquet(path, index=False)
    from strider_jax.core.provenance import provenance

    meta = {**frame.attrs, "provenance": provenance()}
    (out / META_NAME).write_text(json.dumps(meta, indent=2, default=float))
    return path


def load_robust(out: str | Path) -> pd.DataFrame:
    """Read back a table written by :func:`write_robust` (``attrs`` restored).

    Raises:
        ValueError: ``out`` holds no ``robust.parquet``.
    """
    out = Path(out)
    if not (out / RESULT_NAME).is_file():
        raise ValueError(f"{str(out)!r} holds no {RESULT_NAME} (the output of strider robust)")
    frame = pd.read_parquet(out / RESULT_NAME)
    meta = out / META_NAME
    if meta.is_file():
        frame.attrs.update(json.loads(meta.read_text()))
    return frame


def records(frame: pd.DataFrame, axes: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """The JSON records of ``strider robust``: one per design, ``design_id``, ``p_valid``,
    ``robust_cost``, ``mean_cost``, ``penalty``, nominal ``cost``/``valid``/``failure``,
    ``margins`` ``{name: {nominal, min, mean, p}}`` and ``params`` (``axes``, default all)."""
    names = list(axes) if axes else [p for p in PARAM_NAMES if p in frame]
    out = []
    for _, row in frame.iterrows():
        out.append({
            "design_id": int(row["design_id"]),
            "p_valid": float(row["p_valid"]), "robust_cost": float(row["robust_cost"]),
            "mean_cost": float(row["mean_cost"]), "penalty": float(row["penalty"]),
            "cost": float(row["cost"]), "valid": bool(row["valid"]),
            "failure": str(row["failure"]),
            "margins": {m: {"nominal": float(row[m]), "min": float(row[f"{m}_min"]),
                            "mean": float(row[f"{m}_mean"]), "p": float(row[f"{m}_p"])}
                        for m in MARGIN_NAMES},
            "params": {p: float(row[p]) for p in names},
        })
    return out

