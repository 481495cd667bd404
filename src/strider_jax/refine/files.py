"""The files a refinement writes to its folder (both methods, ``strider refine --out DIR``)
and the settings file that a later check of its designs reads (``strider crosscheck
--from DIR``). Host-only (json); importing it loads no JAX beyond :mod:`strider_jax.refine`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from strider_jax.core.config import MODEL_KEYS

__all__ = ["OUTPUTS", "SETTINGS_FILE", "TABLE_FILE", "read_settings", "run_fields",
           "write_settings"]

TABLE_FILE = "refine.parquet"
"""One row per start (:func:`~strider_jax.refine.tables.refinement_table`)."""

OUTPUTS: tuple[str, ...] = (TABLE_FILE, "convergence.parquet", "convergence.png")
"""The table, the convergence log and its figure, in that order."""

SETTINGS_FILE = "refine.json"
"""The run's fields and simulation settings (:func:`write_settings`)."""


def write_settings(out_dir: str | Path, config: Any, **fields: Any) -> str:
    """Write ``out_dir/refine.json``: ``fields`` and the simulation settings
    (:data:`~strider_jax.core.config.MODEL_KEYS` of ``config``) under ``"config"``, so that
    a check of the refined designs (``strider crosscheck --from``) simulates them alike, and
    the version and commit that wrote it under ``"provenance"``.

    Returns:
        its path.
    """
    from strider_jax.core.provenance import provenance

    path = Path(out_dir) / SETTINGS_FILE
    path.write_text(json.dumps({**fields, "config": config.to_dict(MODEL_KEYS),
                                "provenance": provenance()}, indent=2, default=str))
    return str(path)


def run_fields(box: Any, settings: Any, args: Any) -> dict[str, Any]:
    """What a refinement's ``refine.json`` records beside its config, so that the run can
    be repeated: the box as used (``{name: [low, high]}``: a default box depends on the
    first start), every optimiser or solver setting (a dataclass), and where the starts
    came from (``--from``, ``--top``, or ``--starts`` and ``--seed``)."""
    import dataclasses

    starts = ({"from": args.source, "top": args.top} if getattr(args, "source", None)
              else {"starts": getattr(args, "starts", None), "seed": getattr(args, "seed", None)})
    return {"bounds": box.bounds(), "settings": dataclasses.asdict(settings),
            "start_from": starts}


def read_settings(directory: str | Path) -> dict[str, Any]:
    """The simulation settings ``directory/refine.json`` records (``{}`` without one)."""
    path = Path(directory) / SETTINGS_FILE
    if not path.is_file():
        return {}
    return dict(json.loads(path.read_text()).get("config", {}))
