"""Flat result tables: one row per design, columns named by the public parameter and
metric names, ``failure`` as a pandas categorical of :class:`Failure` labels.

Host-only code (pandas); nothing here is traced, and importing it loads no JAX.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from strider_jax.core.config import check_count
from strider_jax.core.names import METRIC_NAMES, design_ids
from strider_jax.core.params import PARAM_NAMES
from strider_jax.tables.masks import FAILURE_DTYPE, ok_mask, valid_from_margins, valid_mask

if TYPE_CHECKING:
    from strider_jax.core.design import Design
    from strider_jax.core.types import StepResult

__all__ = ["FAILURE_DTYPE", "results_frame", "failure_categorical", "ok_mask", "valid_mask",
           "valid_from_margins", "rank_order", "best_rows"]

def failure_categorical(codes: Any) -> pd.Categorical:
    """Integer failure codes (B,) -> categorical of labels."""
    codes = np.asarray(codes, dtype=np.int64)
    return pd.Categorical.from_codes(codes, dtype=FAILURE_DTYPE)


def rank_order(frame: pd.DataFrame, by: str = "cost", ascending: bool = True,
               ok_only: bool = True) -> np.ndarray:
    """Row positions best first: valid steps first, then by ``by``, ties by ``design_id``.

    Rows whose ``by`` is NaN never rank (an inf, such as a torque limit that is off, ranks
    last or first); with ``ok_only`` only ``failure == ok`` rows rank (a valid row is always
    ok). Returns an int array of positions into ``frame``.
    """
    value = (1.0 if ascending else -1.0) * frame[by].to_numpy(dtype=np.float64)
    keep = ~np.isnan(value)
    if ok_only:
        keep &= ok_mask(frame)
    idx = np.flatnonzero(keep)
    ids = (frame["design_id"].to_numpy() if "design_id" in frame.columns
           else np.arange(len(frame)))[idx]
    invalid = ~valid_mask(frame)[idx]
    return idx[np.lexsort((ids, value[idx], invalid))]


def best_rows(frame: pd.DataFrame, n: int, by: str = "cost", ascending: bool = True,
              ok_only: bool = True) -> pd.DataFrame:
    """The ``n`` best rows of ``frame`` in :func:`rank_order` (valid first, then ``by``);
    all of them where it has fewer.

    Raises:
        ValueError: ``n`` not an integer >= 1.
    """
    n = check_count(n, "n")
    return frame.iloc[rank_order(frame, by, ascending, ok_only)[:n]]


def results_frame(design: Design, result: StepResult,
                  design_id: Any | None = None) -> pd.DataFrame:
    """One row per design: ``design_id``, every parameter, every metric, ``valid``,
    ``failure``.

    Args:
        design: batched design, fields (B, ...).
        result: its results, fields (B,).
        design_id: integer ids (B,), default ``arange(B)``.
    """
    from strider_jax.core.design import design_to_columns

    params = {name: np.atleast_1d(v) for name, v in design_to_columns(design).items()}
    n = len(next(iter(params.values())))
    data: dict[str, Any] = {"design_id": design_ids(design_id, n)}
    data.update({name: params[name] for name in PARAM_NAMES})
    data.update({name: np.atleast_1d(np.asarray(getattr(result, name), dtype=np.float64))
                 for name in METRIC_NAMES})
    data["valid"] = np.atleast_1d(np.asarray(result.valid, dtype=bool))
    data["failure"] = failure_categorical(np.atleast_1d(result.failure))
    return pd.DataFrame(data)
