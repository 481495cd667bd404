"""Reading a sweep's results directory (no JAX): the chunk files as pandas frames with
their constant columns restored, the kept trajectories, failure counts, the best designs,
run records and the simulation settings (:mod:`strider_jax.sweep.store` holds the layout,
the writes and the verification every reader goes through).

Host-only code (pyarrow, pandas); nothing here is traced.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from strider_jax.core.config import model_settings
from strider_jax.core.failure import Failure
from strider_jax.core.names import METRIC_NAMES
from strider_jax.core.params import PARAM_NAMES
from strider_jax.sweep.store import (
    _COLUMNS,
    _LABELS,
    META_KEY,
    ROBUST_COLUMNS,
    RUNS,
    SAMPLER_COLUMNS,
    TRAJECTORIES,
    _require_sweep,
    _verified_files,
    chunk_path,
    done_chunks,
    load_json,
    load_manifest,
    trajectory_files,
    verify_trajectories,
)
from strider_jax.tables.masks import FAILURE_DTYPE

__all__ = [
    "Completeness",
    "completeness",
    "partial_note",
    "load",
    "load_trajectories",
    "top_designs",
    "failure_counts",
    "read_chunk",
    "restore_constants",
    "chunk_meta",
    "table_frame",
    "runs",
    "sweep_settings",
    "verified_chunks",
]


def read_chunk(path: Path, columns: Sequence[str] | None = None,
               design_ids: Sequence[int] | None = None) -> pa.Table:
    """One chunk file with its constant parameters restored, columns in canonical order.

    Args:
        path: the chunk file.
        columns: only these columns (default all).
        design_ids: only these rows.
    """
    filters = [("design_id", "in", list(design_ids))] if design_ids is not None else None
    try:
        stored = set(pq.read_schema(path).names)
        wanted = (list(columns) if columns is not None else
                  [*_COLUMNS, *(c for c in (*ROBUST_COLUMNS, *SAMPLER_COLUMNS)
                                if c in stored)])
        table = pq.read_table(path, columns=[c for c in wanted if c in stored], filters=filters)
        meta = chunk_meta(path)
    except (OSError, pa.ArrowException) as err:
        raise ValueError(f"chunk file {str(path)!r} cannot be read ({err})") from None
    return restore_constants(table, meta, wanted)


def restore_constants(table: pa.Table, meta: Mapping[str, Any] | None = None,
                      columns: Sequence[str] | None = None) -> pa.Table:
    """``table`` with the parameters stored as chunk constants made columns again.

    Args:
        table: a chunk table (as read, or from :func:`chunk_table`).
        meta: its bookkeeping (default: from the table's own metadata).
        columns: the columns wanted, in order (default all).
    """
    if meta is None:
        raw = (table.schema.metadata or {}).get(META_KEY)
        meta = load_json(raw) if raw else {}
    constants = meta.get("constants", {})
    dtype = np.dtype(meta.get("dtype", "float64"))
    out = {}
    for name in columns if columns is not None else _COLUMNS:
        if name in table.column_names:
            out[name] = table.column(name)
        elif name in constants:
            out[name] = pa.array(np.full(table.num_rows, constants[name], dtype=dtype))
        else:
            raise ValueError(f"results table has no column {name!r}")
    return pa.table(out)


def chunk_meta(path: Path) -> dict[str, Any]:
    """The ``strider`` bookkeeping stored in one chunk file."""
    try:
        meta = pq.read_schema(path).metadata or {}
        return load_json(meta[META_KEY]) if META_KEY in meta else {}
    except (OSError, ValueError, pa.ArrowException) as err:
        raise ValueError(f"chunk file {str(path)!r} cannot be read ({err})") from None


def table_frame(table: pa.Table, sort: bool = True) -> pd.DataFrame:
    """An Arrow results table as a DataFrame (``failure`` categorical), sorted by id."""
    df = table.to_pandas()
    if "failure" in df:
        df["failure"] = df["failure"].astype(FAILURE_DTYPE)
    if sort and "design_id" in df and not df["design_id"].is_monotonic_increasing:
        df = df.sort_values("design_id", kind="stable")
    return df.reset_index(drop=True)


def load(out: str | Path, columns: Sequence[str] | None = None) -> pd.DataFrame:
    """Every finished row of a sweep as one table, sorted by ``design_id``.

    Args:
        out: the results directory.
        columns: only these columns (``design_id`` is always included).

    Returns:
        A DataFrame with ``design_id``, every parameter, every metric (including the cost
        terms) and ``failure`` (categorical, :data:`~strider_jax.tables.frames.FAILURE_DTYPE`).
        An unfinished sweep gives the rows of its finished chunks.

    Raises:
        ValueError: ``out`` is not a results directory, a damaged manifest, a damaged or
            missing chunk file (named), or an unknown column.
    """
    out = _require_sweep(Path(out))
    if columns is not None:
        unknown = [c for c in columns
                   if c not in (*_COLUMNS, *ROBUST_COLUMNS, *SAMPLER_COLUMNS)]
        if unknown:
            raise ValueError(f"unknown column(s) {', '.join(unknown)}; known: "
                             f"{', '.join(_COLUMNS)}")
        columns = ["design_id", *[c for c in columns if c != "design_id"]]
    files = _verified_files(out)
    if not files:
        empty = {c: pd.Series(dtype=np.float64) for c in columns or _COLUMNS}
        empty["design_id"] = pd.Series(dtype=np.int64)
        if "failure" in empty:
            empty["failure"] = pd.Series(dtype=FAILURE_DTYPE)
        return pd.DataFrame(empty)
    return table_frame(pa.concat_tables(read_chunk(f, columns) for f in files))


def load_trajectories(out: str | Path) -> pd.DataFrame:
    """The kept trajectories of a sweep, long format, sorted by ``design_id`` and ``t``.

    Columns: :data:`TRAJECTORY_COLUMNS` (``design_id``, ``t`` [s], ``q1..q4`` [rad],
    ``qd1..qd4`` [rad/s], ``foot_x``, ``foot_y`` [m]), and in liftoff mode
    :data:`CONTACT_COLUMNS` (``force_t``, ``force_n`` [N], ``contact_phase``); only samples
    with ``t`` up to each step's end.

    Raises:
        ValueError: not a results directory, or the sweep kept no trajectories.
    """
    out = _require_sweep(Path(out))
    files = trajectory_files(out)
    problems = verify_trajectories(out, load_manifest(out))
    if problems:
        shown = "; ".join(f"{TRAJECTORIES}/{k} {v}" for k, v in list(problems.items())[:5])
        raise ValueError(f"{str(out)!r}: {len(problems)} damaged trajectory file(s): {shown}. "
                         f"Run `strider sweep SPEC --out {out}` again with the sweep's spec "
                         "to recompute them")
    if not files:
        raise ValueError(f"{str(out)!r} holds no trajectories: set [output] trajectories = true "
                         "or best = N in the spec")
    tables = []
    for f in files:
        try:
            tables.append(pq.read_table(f))
        except (OSError, pa.ArrowException) as err:
            raise ValueError(f"trajectory file {str(f)!r} cannot be read ({err}); run "
                             f"`strider sweep SPEC --out {out}` again to recompute it after "
                             "deleting it") from None
    df = pa.concat_tables(tables).to_pandas()
    df = df.drop_duplicates(["design_id", "t"])
    return df.sort_values(["design_id", "t"], kind="stable").reset_index(drop=True)


def failure_counts(out: str | Path) -> dict[str, Any]:
    """Counts over the finished chunks, from their metadata (no row is read).

    Every chunk file is first checked against its record.

    Returns:
        ``{"chunks", "rows", "valid", "invalid", "invalid_by": {rule: n},
        "failures": {label: n}}``; ``valid``: rows that make a valid step (chunks written
        before it was in the metadata read their ``valid`` column).

    Raises:
        ValueError: a damaged or missing chunk file (named), or a damaged manifest.
    """
    total: dict[str, Any] = {"chunks": 0, "rows": 0, "valid": 0, "invalid": 0,
                             "invalid_by": {}, "failures": dict.fromkeys(_LABELS, 0)}
    for f in _verified_files(Path(out)):
        meta = chunk_meta(f)
        total["chunks"] += 1
        total["rows"] += int(meta.get("rows", 0))
        total["valid"] += int(meta["valid"]) if "valid" in meta else int(
            np.count_nonzero(pq.read_table(f, columns=["valid"]).column("valid")))
        total["invalid"] += int(meta.get("invalid", 0))
        for key, n in meta.get("invalid_by", {}).items():
            total["invalid_by"][key] = total["invalid_by"].get(key, 0) + int(n)
        for key, n in meta.get("failures", {}).items():
            total["failures"][key] = total["failures"].get(key, 0) + int(n)
    return total


def _codes(column: pa.ChunkedArray) -> np.ndarray:
    arr = column.combine_chunks()
    lookup = np.array([int(Failure.from_label(x)) for x in arr.dictionary.to_pylist()])
    return lookup[np.asarray(arr.indices)]


def top_designs(out: str | Path, n: int = 10, by: str = "cost", ascending: bool = True,
                ok_only: bool = True) -> pd.DataFrame:
    """The ``n`` best rows, valid steps first, then by ``by``, streaming over the chunks.

    The ranking is :func:`strider_jax.tables.frames.rank_order`: every valid step (all
    ``margin_*`` > 0, docs/model.md *Valid step*) ranks before every step that is not,
    then smaller ``by`` first (``ascending``), ties by ``design_id``.

    Args:
        out: the results directory.
        n: how many rows.
        by: the metric (or parameter) to rank by.
        ascending: smallest first (True, the default, fits ``cost``).
        ok_only: only designs whose step succeeded (``failure == "ok"``).

    Returns:
        Full rows as in :func:`load`, best first; NaN values never rank.

    Raises:
        ValueError: not a results directory, ``n < 1``, an unknown column, or a damaged or
            missing chunk file (named).
    """
    out = _require_sweep(Path(out))
    if n < 1:
        raise ValueError(f"n = {n} is invalid; allowed: integer >= 1")
    if by not in (*METRIC_NAMES, *PARAM_NAMES, *ROBUST_COLUMNS):
        raise ValueError(f"unknown column {by!r} to rank by; metrics: {', '.join(METRIC_NAMES)}")
    sign = 1.0 if ascending else -1.0
    keys, invalids, ids, files = [], [], [], []
    chunk_files = _verified_files(out)
    for k, f in enumerate(chunk_files):
        wanted = ["design_id", by, "failure"]
        if "valid" in pq.read_schema(f).names:
            wanted.append("valid")
        t = read_chunk(f, wanted)
        value = sign * t.column(by).to_numpy().astype(np.float64)
        invalid = (~t.column("valid").to_numpy(zero_copy_only=False).astype(bool)
                   if "valid" in wanted else np.ones(len(value), dtype=bool))
        keep = ~np.isnan(value)  # an inf (a limit that is off) ranks; NaN never
        if ok_only:
            keep &= _codes(t.column("failure")) == int(Failure.OK)
        idx = np.flatnonzero(keep)
        id_k = t.column("design_id").to_numpy()
        idx = idx[np.lexsort((id_k[idx], value[idx], invalid[idx]))[:n]]
        keys.append(value[idx])
        invalids.append(invalid[idx])
        ids.append(id_k[idx])
        files.append(np.full(len(idx), k))
    if not keys or not sum(len(k) for k in keys):
        return load(out).iloc[:0]
    key, id_, file = np.concatenate(keys), np.concatenate(ids), np.concatenate(files)
    order = np.lexsort((id_, key, np.concatenate(invalids)))[:n]
    parts = []
    for k in np.unique(file[order]):
        wanted = id_[order][file[order] == k].tolist()
        parts.append(read_chunk(chunk_files[k], design_ids=wanted))
    df = table_frame(pa.concat_tables(parts))
    rank = {int(d): r for r, d in enumerate(id_[order])}
    df = df.iloc[np.argsort([rank[int(d)] for d in df["design_id"]], kind="stable")]
    return df.reset_index(drop=True)


@dataclass(frozen=True)
class Completeness:
    """How much of a sweep's plan is in its folder.

    Attributes:
        done: chunks present, of ``n_chunks`` planned.
        missing: indices of the chunks not (yet) there, ascending.
    """

    done: int
    n_chunks: int
    missing: tuple[int, ...]

    @property
    def complete(self) -> bool:
        return not self.missing

    def note(self) -> str | None:
        """``"partial: 5 of 6 chunks (1 missing: chunk-00000003); best of what is
        there"``, or None for a complete sweep (the first line of ``top``, ``report``,
        ``front`` on a partial sweep)."""
        if self.complete:
            return None
        names = ", ".join(chunk_path(Path("."), i).stem for i in self.missing[:3])
        more = f", ... {len(self.missing) - 3} more" if len(self.missing) > 3 else ""
        return (f"partial: {self.done} of {self.n_chunks} chunks ({len(self.missing)} "
                f"missing: {names}{more}); best of what is there")


def completeness(out: str | Path, manifest: dict[str, Any] | None = None) -> Completeness:
    """The chunks of ``out`` present and missing against its manifest's plan (no chunk is
    read; the readers verify what is there); ``manifest``: ``out``'s, where the caller has
    loaded it (:func:`load_manifest`)."""
    manifest = load_manifest(out) if manifest is None else manifest
    n = int(manifest["n_chunks"])
    done = {i for i in done_chunks(Path(out)) if i < n}
    missing = tuple(i for i in range(n) if i not in done) if len(done) < n else ()
    return Completeness(len(done), n, missing)


def partial_note(out: str | Path) -> str | None:
    """:meth:`Completeness.note` of ``out``: a first line for a partial sweep, else None."""
    return completeness(out).note()


def verified_chunks(out: str | Path) -> list[Path]:
    """The chunk files of a results directory, each checked against its record and its
    place (as every reader here does).

    Raises:
        ValueError: not a results directory, a damaged manifest, or a damaged, foreign or
            missing chunk file (named).
    """
    return _verified_files(_require_sweep(Path(out)))


def runs(out: str | Path) -> list[dict[str, Any]]:
    """The run records of a results directory, oldest first."""
    folder = Path(out) / RUNS
    if not folder.is_dir():
        return []
    records = []
    for f in sorted(folder.glob("*.json")):
        try:
            record = load_json(f.read_text())
        except (OSError, ValueError):
            continue  # a damaged run record is only bookkeeping
        if isinstance(record, dict):
            records.append(record)
    return sorted(records, key=lambda r: str(r.get("started", "")))


def sweep_settings(out: str | Path) -> dict[str, Any]:
    """The flat simulation settings of a sweep (:data:`~strider_jax.core.config.MODEL_KEYS`)
    from its manifest, as ``--set`` would give them."""
    manifest = load_manifest(out)
    config = dict(manifest.get("config", {}))
    if "precision" in manifest:  # the sweep's own, as run (the top level wins)
        config["precision"] = manifest["precision"]
    return model_settings(config)
