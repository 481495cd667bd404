"""Flat result tables: one row per design, columns named by the public parameter and
metric names, ``failure`` as a pandas categorical of :class:`Failure` labels.

Host-only code (pandas); nothing here is traced.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from strider_jax.design import PARAM_NAMES, Design, design_to_columns
from strider_jax.failure import Failure
from strider_jax.types import METRIC_NAMES, StepResult

__all__ = ["FAILURE_DTYPE", "results_frame", "failure_categorical", "ok_mask"]

FAILURE_DTYPE = pd.CategoricalDtype([m.label for m in Failure], ordered=False)


def failure_categorical(codes: Any) -> pd.Categorical:
    """Integer failure codes (B,) -> categorical of labels."""
    codes = np.asarray(codes, dtype=np.int64)
    return pd.Categorical.from_codes(codes, dtype=FAILURE_DTYPE)


def ok_mask(frame: pd.DataFrame) -> np.ndarray:
    """True where the step succeeded (``failure == "ok"``), (B,) bool."""
    return frame["failure"].astype(str).to_numpy() == Failure.OK.label


def results_frame(design: Design, result: StepResult,
                  design_id: Any | None = None) -> pd.DataFrame:
    """One row per design: ``design_id``, every parameter, every metric, ``failure``.

    Args:
        design: batched design, fields (B, ...).
        result: its results, fields (B,).
        design_id: integer ids (B,), default ``arange(B)``.
    """
    params = {name: np.atleast_1d(v) for name, v in design_to_columns(design).items()}
    n = len(next(iter(params.values())))
    ids = np.arange(n) if design_id is None else np.asarray(design_id)
    data: dict[str, Any] = {"design_id": ids.astype(np.int64)}
    data.update({name: params[name] for name in PARAM_NAMES})
    data.update({name: np.atleast_1d(np.asarray(getattr(result, name), dtype=np.float64))
                 for name in METRIC_NAMES})
    data["failure"] = failure_categorical(np.atleast_1d(result.failure))
    return pd.DataFrame(data)
