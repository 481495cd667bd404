"""Any set of designs through the sweep kernel, in chunks, as result tables
(:func:`evaluate`, :func:`evaluate_iter`)."""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.core.config import Config
from strider_jax.core.design import Design, make_design
from strider_jax.core.names import design_ids
from strider_jax.core.params import param
from strider_jax.core.settings import split_settings
from strider_jax.sweep import results
from strider_jax.sweep.kernel import Kernel, auto_chunk, invalid_mask, raise_invalid, select_devices
from strider_jax.sweep.pipeline import Batch, Pipeline

__all__ = ["evaluate", "evaluate_iter"]


def _evaluate_inputs(columns: Mapping[str, Any], base_settings: Mapping[str, Any] | None,
                     config: Config | None) -> tuple[dict[str, np.ndarray], int, Design, Config]:
    design_over, config_over = split_settings(dict(base_settings or {}))
    config = (config or Config()).replace(**config_over)
    config.check_runtime()
    cols = {}
    for name, col in columns.items():
        param(name)
        if name in design_over:
            raise ValueError(f"{name!r} is given both as a column and in base_settings")
        cols[name] = np.atleast_1d(np.asarray(col, dtype=np.float64))
    if not cols:
        raise ValueError("evaluate needs at least one column of design values")
    lengths = {len(c) for c in cols.values()}
    if len(lengths) != 1:
        raise ValueError(f"columns have different lengths: "
                         f"{ {k: len(v) for k, v in cols.items()} }")
    return cols, lengths.pop(), make_design(design_over, dtype=config.dtype), config


def evaluate_iter(columns: Mapping[str, Any], base_settings: Mapping[str, Any] | None = None,
                  config: Config | None = None, chunk: int | None = None, *,
                  devices: int | Sequence[Any] | None = None,
                  design_id: np.ndarray | None = None, invalid: str = "error",
                  trajectories: bool = False) -> Iterator[tuple[pd.DataFrame, Any]]:
    """Run arbitrary designs through the sweep kernel, one chunk at a time.

    Yields ``(frame, trajectories)`` per chunk: ``frame`` as :func:`evaluate`'s rows of that
    chunk; ``trajectories`` the long-format trajectory frame, or None.
    """
    cols, n, base, config = _evaluate_inputs(columns, base_settings, config)
    if invalid not in ("error", "skip"):
        raise ValueError(f"invalid = {invalid!r} is invalid; allowed: error | skip")
    ids = design_ids(design_id, n)
    devs = select_devices(devices)
    if invalid == "error":
        bad, _ = invalid_mask(cols, base)
        if bad.any():
            raise_invalid(cols, bad, ids, base)
    chunk = chunk or auto_chunk(devs, config, trajectories, n)
    names = tuple(cols)
    # no designs: one empty chunk, so that the table has its columns (as when all are skipped)
    kernel = Kernel(config, names, devs, max(1, min(chunk, n)), trajectories=trajectories)
    pipe = Pipeline(kernel, base, invalid)
    step = kernel.batch
    pending: deque[Batch] = deque()

    def emit(batch: Batch) -> tuple[pd.DataFrame, Any]:
        data = pipe.collect(batch)
        frame = results.table_frame(results.restore_constants(pipe.table(batch, data, {})),
                                     sort=False)
        traj = None
        if trajectories and data["rows"]:
            traj = pipe.trajectory_table(batch, data).to_pandas()
        return frame, traj

    for k, start in enumerate(range(0, max(n, 1), step)):
        stop = min(start + step, n)
        part = {name: c[start:stop] for name, c in cols.items()}
        pending.append(pipe.dispatch(k, start, ids[start:stop], part))
        if len(pending) > 1:
            yield emit(pending.popleft())
    while pending:
        yield emit(pending.popleft())


def evaluate(columns: Mapping[str, Any], base_settings: Mapping[str, Any] | None = None,
             config: Config | None = None, chunk: int | None = None, *,
             devices: int | Sequence[Any] | None = None, design_id: np.ndarray | None = None,
             invalid: str = "error") -> pd.DataFrame:
    """Run an arbitrary set of designs through the sweep kernel, in chunks.

    Args:
        columns: ``{name: (N,)}`` values of the varied design parameters.
        base_settings: flat settings of the fixed design (and static settings such as
            ``dt``, applied to ``config``).
        config: static settings (default :class:`Config`); its precision is the table's.
        chunk: designs per kernel call (default :func:`auto_chunk`); the kernel compiles
            once per (config, column names, devices, chunk).
        devices: local devices (None: all; N: the first N).
        design_id: ids of the rows (default ``0..N-1``).
        invalid: ``"error"`` raises on the first invalid design naming the rule;
            ``"skip"`` leaves invalid designs out of the table.

    Returns:
        One row per (valid) design, as :func:`strider_jax.sweep.load`, in input order.

    Raises:
        ValueError: an unknown parameter, unequal column lengths, an invalid design (with
            ``invalid="error"``) or ``f64`` without x64.
    """
    frames = [f for f, _ in evaluate_iter(columns, base_settings, config, chunk,
                                          devices=devices, design_id=design_id,
                                          invalid=invalid)]
    return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
