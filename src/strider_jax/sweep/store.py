"""The results directory of a sweep as a store: its layout, the manifest, atomic writes of
chunk files and their records, and their verification.

Layout of ``DIR``::

    spec.toml                     the spec as given
    manifest.json                 spec hash, versions, devices, precision, counts, times
    chunks/chunk-00000000.parquet one file per finished chunk (rows sorted by design_id)
    records/chunk-00000000.json   its record: rows, bytes, SHA-256, chunk index, spec hash,
                                  writer
    trajectories/*.parquet        kept trajectories (long format), if the spec keeps any
    records/trajectories/*.json   their records (as the chunks'; chunk index or "best")
    runs/*.json                   one record per process and run (devices, timing)
    damaged/<time>-<pid>/...      files a resume found damaged and recomputed, kept as found

Every file is written to a temporary name in its final folder and renamed into place
(``os.replace``, atomic on POSIX file systems), so a process killed at any moment leaves
finished chunks intact and at worst a ``.*.parquet.tmp`` file that the next run deletes.
A chunk file exists exactly when its chunk is done; a chunk's trajectory file is renamed
into place before its results file, and its record (``records/chunk-*.json``) just
before it.

Verification: every reader (:func:`load`, :func:`top_designs`, :func:`failure_counts`,
hence ``strider info``, ``top``, ``report``, ``plot``) and every resume checks each chunk
file against its record (size and SHA-256; digests are cached per file identity within a
process). A complete sweep's manifest also lists every chunk's record (``"chunks"``) and
every trajectory file's (``"trajectories"``), so a deleted file is noticed too. Each chunk
also proves its place (:func:`check_place`): its record and its own metadata name its
chunk index and the manifest's spec hash, its metadata the id range the plan gives that
index, and its ``design_id`` column strictly increasing ids inside it; a chunk copied from
another sweep or from another chunk is damaged like a corrupted one (named by every
reader; recomputed on resume). Trajectory files are checked the same way
(:func:`verify_trajectories`: ``load_trajectories``, ``strider info``, resume). A damaged
or missing chunk raises a ``ValueError`` naming the file (pyarrow's errors never escape);
``strider sweep`` on the folder recomputes exactly those chunks, moving the damaged files
into ``damaged/`` (:func:`set_aside`). A damaged manifest raises
a ``ValueError`` naming it; ``strider sweep`` with the sweep's spec rebuilds it from the
chunks, which carry their own metadata.

Chunk files hold ``design_id`` (int64), every parameter of
:data:`~strider_jax.core.design.PARAM_NAMES` that varies within the chunk (inertias resolved),
every metric of :data:`~strider_jax.physics.metrics.METRIC_NAMES` (float32 for ``f32`` sweeps,
float64 for ``f64``), ``valid`` (bool: every ``margin_*`` > 0) and ``failure``
(dictionary-encoded labels). Their Parquet metadata key
``strider`` holds the chunk's bookkeeping (id range, row and failure counts, designs left
out as invalid) and the values of the parameters constant in the chunk; read chunk files
with :func:`load` or :func:`read_chunk`, which restore those columns.

Host-only code (pyarrow, pandas); nothing here is traced.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import hashlib
import json
import math
import os
import re
import shutil
import socket
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from strider_jax.core.failure import Failure
from strider_jax.core.names import MARGIN_NAMES, METRIC_NAMES
from strider_jax.core.params import PARAM_NAMES
from strider_jax.tables.masks import valid_from_margins

__all__ = [
    "FORMAT",
    "MANIFEST",
    "TRAJECTORY_COLUMNS",
    "CONTACT_COLUMNS",
    "ROBUST_COLUMNS",
    "SAMPLER_COLUMNS",
    "chunk_path",
    "chunk_records",
    "chunk_table",
    "check_chunk",
    "done_chunks",
    "dump_json",
    "load_json",
    "load_manifest",
    "read_manifest",
    "remove_stale_temporaries",
    "trajectory_table",
    "verify_chunks",
    "wipe",
    "write_chunk",
    "write_json",
    "write_run_record",
    "write_trajectories",
    "verify_trajectories",
    "write_table",
    "now",
    "set_aside",
    "DAMAGED",
]

FORMAT = 3
"""Results format: 2 adds the chunk records (checksums), 3 the trajectory records; format 1
and 2 folders still load (a format-2 trajectory file without a record is only read)."""


MANIFEST = "manifest.json"


SPEC_FILE = "spec.toml"


CHUNKS = "chunks"


TRAJECTORIES = "trajectories"


RECORDS = "records"


RUNS = "runs"


DAMAGED = "damaged"
"""Where a resume moves the damaged files it recomputes (:func:`set_aside`); no reader
looks there."""


META_KEY = b"strider"


TRAJECTORY_COLUMNS = ("design_id", "t", "q1", "q2", "q3", "q4", "qd1", "qd2", "qd3", "qd4",
                      "foot_x", "foot_y")


CONTACT_COLUMNS = ("force_t", "force_n", "contact_phase")
"""Extra trajectory columns of a ``contact = "liftoff"`` sweep: the ground force on the swing
foot (tangential, normal) [N] and the :class:`~strider_jax.physics.contact.Phase` code."""


_CHUNK_RE = re.compile(r"^chunk-(\d{8})\.parquet$")


_LABELS = [m.label for m in Failure]


_COLUMNS = ("design_id", *PARAM_NAMES, *METRIC_NAMES, "valid", "failure")


ROBUST_COLUMNS = ("p_valid", "robust_cost", "mean_cost", "penalty")
"""Columns of a sweep whose spec has a ``[robust]`` table (after ``failure``)."""
SAMPLER_COLUMNS = ("found_by", "round")
"""Columns of a ``[sample] method = "valid"`` sweep: how each design was found (``sobol``,
``neighbour``, ``near_valid``) and its round (:mod:`strider_jax.sweep.sampling`)."""


def now(timespec: str = "seconds") -> str:
    """The current UTC time, ISO 8601 to ``timespec`` (``"microseconds"`` for a run's start,
    which names its record)."""
    return _dt.datetime.now(_dt.UTC).isoformat(timespec=timespec)


def chunk_path(out: Path, index: int, folder: str = CHUNKS) -> Path:
    """``DIR/chunks/chunk-00000012.parquet`` (or under ``folder``)."""
    return Path(out) / folder / f"chunk-{index:08d}.parquet"


def _tmp_name(path: Path) -> Path:
    token = f"{socket.gethostname()}-{os.getpid()}"
    return path.with_name(f".{path.stem}.{token}.parquet.tmp")


def write_table(table: pa.Table, path: Path, **options: Any) -> None:
    """Write ``table`` to ``path`` atomically (temporary file in the same folder, rename).

    ``options`` go to ``pyarrow.parquet.write_table``.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        pq.write_table(table, tmp, **options)
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_error(path: Path, err: OSError) -> OSError:
    """The error of a failed write of ``path`` (e.g. ENOSPC), naming the file and the way
    out."""
    why = err.strerror or errno.errorcode.get(err.errno or 0, str(err))
    return OSError(err.errno, f"could not write {path} ({why}); the chunks finished so far "
                   "are kept: fix the disk and run the same `strider sweep` again to resume")


def write_run_record(out: Path, started: str, fields: Mapping[str, Any]) -> Path:
    """This process's record of a run, ``runs/<started>-<host>-<pid>.json``: ``started``,
    ``finished`` (now), ``host``, ``pid``, then ``fields``, then the provenance (version,
    commit). Written again under the same name when a later stage of the run fails.

    Raises:
        OSError: the write failed (:func:`write_error`: the file named, the way out).
    """
    from strider_jax.core.provenance import provenance

    host, pid = socket.gethostname(), os.getpid()
    record = {"started": started, "finished": now(), "host": host, "pid": pid, **fields,
              **provenance()}
    stamp = started.replace(":", "").replace("-", "").replace("+", "_").replace(".", "_")
    path = out / RUNS / f"{stamp}-{host}-{pid}.json"
    try:
        write_json(record, path)
    except OSError as err:
        raise write_error(path, err) from err
    return path


_FLOAT_TAG = "__float__"


def _tag_floats(obj: Any) -> Any:
    """``obj`` with every non-finite float as ``{"__float__": "inf"}`` (or ``"-inf"``,
    ``"nan"``): strict JSON has no such numbers (a bare ``Infinity`` was read by ``jq`` as
    1.8e308 and refused by other parsers)."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return {_FLOAT_TAG: repr(obj)}
    if isinstance(obj, Mapping):
        return {k: _tag_floats(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_tag_floats(v) for v in obj]
    return obj


def _untag_floats(table: dict[str, Any]) -> Any:
    return float(table[_FLOAT_TAG]) if set(table) == {_FLOAT_TAG} else table


def dump_json(obj: Any, **options: Any) -> str:
    """The results folder's JSON files (manifest, records, run records): strict, non-finite
    floats tagged (:func:`load_json` reads them back; a chunk's metadata inside its Parquet
    file stays Python's JSON, :func:`chunk_table`)."""
    return json.dumps(_tag_floats(obj), allow_nan=False, **options)


def load_json(text: str | bytes) -> Any:
    """Parse a results folder's JSON, tagged non-finite floats as floats again (a bare
    ``Infinity`` of an older folder too)."""
    return json.loads(text, object_hook=_untag_floats)


def write_json(obj: Any, path: Path) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (:func:`dump_json`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{socket.gethostname()}-{os.getpid()}.tmp")
    try:
        _write_file(tmp, (dump_json(obj, indent=2, sort_keys=False) + "\n").encode())
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def _write_file(path: Path, data: bytes) -> None:
    """Write ``data`` to a new file ``path`` (the one place chunk bytes reach the disk)."""
    with open(path, "wb") as f:
        f.write(data)


def record_path(path: Path) -> Path:
    """The record of the chunk file ``DIR/chunks/chunk-00000012.parquet``:
    ``DIR/records/chunk-00000012.json``; of a trajectory file
    ``DIR/trajectories/NAME.parquet``: ``DIR/records/trajectories/NAME.json``."""
    name = path.with_suffix(".json").name
    if path.parent.name == TRAJECTORIES:
        return path.parent.parent / RECORDS / TRAJECTORIES / name
    return path.parent.parent / RECORDS / name


_DIGESTS: dict[tuple[str, int, int, int, int], str] = {}
"""SHA-256 of each chunk file by identity (path, inode, size, mtime, ctime), per process."""


def _identity(path: Path) -> tuple[str, int, int, int, int]:
    """A file's identity for the per-process memos: a change of its bytes changes its
    ctime even where the mtime is set back (``cp -p``, ``rsync -t``, ``touch -d``)."""
    st = os.stat(path)
    return (str(Path(path).resolve()), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


def _sha256(path: Path) -> str:
    key = _identity(path)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        _DIGESTS[key] = h.hexdigest()
    return _DIGESTS[key]


def write_chunk(table: pa.Table, path: Path) -> None:
    """Write a chunk table and its record atomically (dictionary encoding only for
    ``failure``): bytes to a temporary file, the record (rows, bytes, SHA-256, chunk
    index, spec hash), rename."""
    meta = load_json((table.schema.metadata or {}).get(META_KEY, b"{}"))
    _write_recorded(table, path, meta.get("chunk"), meta.get("spec_hash"),
                    use_dictionary=["failure"], write_statistics=["design_id"])


def write_trajectories(table: pa.Table, path: Path, chunk: int | str,
                       spec_hash: str) -> None:
    """Write a trajectory table and its record (as :func:`write_chunk`; ``chunk``: the
    chunk index, or ``"best"``)."""
    _write_recorded(table, path, chunk, spec_hash)


def _write_recorded(table: pa.Table, path: Path, chunk: int | str | None,
                    spec_hash: str | None, **options: Any) -> None:
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, **options)
    data = sink.getvalue().to_pybytes()
    digest = hashlib.sha256(data).hexdigest()
    from strider_jax.core.provenance import source_tree

    record = {"file": path.name, "rows": table.num_rows, "bytes": len(data), "sha256": digest,
              "chunk": chunk, "spec_hash": spec_hash,
              "written": now(), "host": socket.gethostname(), "pid": os.getpid(),
              "strider_jax_source": source_tree()}  # the code that wrote it
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _tmp_name(path)
    try:
        _write_file(tmp, data)
        write_json(record, record_path(path))
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    with contextlib.suppress(OSError):
        _DIGESTS[_identity(path)] = digest


def _read_record(path: Path) -> dict[str, Any] | None:
    try:
        record = load_json(record_path(path).read_text())
    except (OSError, ValueError):
        return None
    ok = isinstance(record, dict) and all(k in record for k in ("rows", "bytes", "sha256"))
    return record if ok else None


def chunk_records(out: Path) -> dict[int, dict[str, Any]]:
    """``{index: record}`` of the chunk files present with a readable record."""
    records = {}
    for f in _chunk_files(Path(out)):
        record = _read_record(f)
        if record is not None:
            records[int(_CHUNK_RE.match(f.name).group(1))] = record
    return records


def check_chunk(path: Path, record: Mapping[str, Any] | None, legacy: bool = False
                ) -> str | None:
    """Why the chunk file ``path`` is not as recorded, or None when it is.

    Args:
        path: the chunk file.
        record: its record (from ``records/`` or the manifest); None if it has none.
        legacy: a format-1 folder (no records): only check that the file reads.
    """
    if not path.is_file():
        return "is missing"
    if legacy and record is None:
        try:
            pq.read_metadata(path)
        except (OSError, pa.ArrowException) as err:
            return f"cannot be read ({err})"
        return None
    if record is None:
        return f"has no readable record {record_path(path).name}"
    size = path.stat().st_size
    if size != int(record["bytes"]):
        return f"is {size} bytes, {record['bytes']} recorded (cut short or overwritten)"
    if _sha256(path) != record["sha256"]:
        return "does not match its recorded SHA-256 (corrupted)"
    return None


def verify_chunks(out: str | Path, manifest: Mapping[str, Any] | None = None
                  ) -> dict[int, str]:
    """``{index: reason}`` of every damaged chunk of a results directory ({} if none).

    Checks every chunk file present, and with a complete ``manifest`` also every chunk
    the manifest lists (so a deleted one is ``"is missing"``).
    """
    out = Path(out)
    if manifest is None:
        manifest = load_manifest(out)
    listed = {int(k): v for k, v in (manifest.get("chunks") or {}).items()}
    legacy = int(manifest.get("format", 1)) < 2
    present = {int(_CHUNK_RE.match(f.name).group(1)) for f in _chunk_files(out)}
    problems = {}
    for index in sorted(present | set(listed)):
        path = chunk_path(out, index)
        record = _read_record(path) if path.is_file() else None
        reason = check_chunk(path, record or listed.get(index), legacy)
        if reason is None:
            reason = check_place(path, index, record, manifest)
        if reason is not None:
            problems[index] = reason
    return problems


def planned_ids(manifest: Mapping[str, Any], index: int) -> tuple[int, int]:
    """The design ids ``[start, stop)`` the plan of ``manifest`` gives chunk ``index``."""
    size, n = int(manifest["chunk"]), int(manifest["n_designs"])
    return index * size, min((index + 1) * size, n)


_PLACES: dict[tuple[Any, ...], str | None] = {}
"""The outcome of :func:`check_place` by file identity, planned place, spec hash and record,
per process."""


def check_place(path: Path, index: int, record: Mapping[str, Any] | None,
                manifest: Mapping[str, Any]) -> str | None:
    """Why the (checksum-verified) chunk file ``path`` does not belong at chunk ``index`` of
    the sweep of ``manifest``, or None when it does.

    The record and the file's own metadata must name this chunk index and the manifest's
    spec hash, the metadata the planned id range, and the file's ``design_id`` column
    strictly increasing ids inside that range, as many as recorded (a chunk copied from
    another sweep, or from another chunk of this one, is caught here).
    """
    spec_hash = manifest.get("spec_hash")
    if not {"chunk", "n_designs"} <= set(manifest):
        return None
    start, stop = planned_ids(manifest, index)
    key = (_identity(path), index, start, stop, spec_hash,
           json.dumps(record, sort_keys=True, default=str) if record is not None else None)
    if key in _PLACES:
        return _PLACES[key]
    reason = _place_problem(path, index, record, spec_hash, start, stop)
    _PLACES[key] = reason
    return reason


def _place_problem(path: Path, index: int, record: Mapping[str, Any] | None,
                   spec_hash: str | None, start: int, stop: int) -> str | None:
    if record is not None and record.get("chunk") not in (None, index):
        return f"is chunk {record['chunk']}'s file by its record (copied or moved)"
    if record is not None and spec_hash and record.get("spec_hash") not in (None, spec_hash):
        return (f"belongs to another sweep by its record (spec hash "
                f"{str(record['spec_hash'])[:12]} != {spec_hash[:12]})")
    try:
        raw = (pq.read_schema(path).metadata or {}).get(META_KEY)
        meta = load_json(raw) if raw else {}
        ids = pq.read_table(path, columns=["design_id"]).column("design_id").to_numpy()
    except (OSError, ValueError, pa.ArrowException) as err:
        return f"cannot be read ({err})"
    if meta.get("chunk", index) != index:
        return f"holds chunk {meta['chunk']} (copied or moved)"
    if spec_hash and meta.get("spec_hash", spec_hash) != spec_hash:
        return (f"belongs to another sweep (spec hash {str(meta['spec_hash'])[:12]} != "
                f"{spec_hash[:12]})")
    if (meta.get("start", start), meta.get("stop", stop)) != (start, stop):
        return (f"holds designs {meta.get('start')}..{meta.get('stop')}, planned "
                f"{start}..{stop}")
    expected = int(meta.get("rows", len(ids)))
    if len(ids) != expected or (len(ids) and (ids[0] < start or ids[-1] >= stop
                                               or np.any(np.diff(ids) <= 0))):
        return (f"holds design ids outside or repeated in its planned range {start}..{stop} "
                "(not this chunk's designs)")
    if expected + int(meta.get("invalid", 0)) != stop - start:
        return f"accounts for {expected + int(meta.get('invalid', 0))} designs, planned " \
               f"{stop - start}"
    return None


def trajectory_records(out: Path) -> dict[str, dict[str, Any]]:
    """``{file name: record}`` of the trajectory files present with a readable record."""
    return {f.name: r for f in trajectory_files(out) if (r := _read_record(f)) is not None}


def trajectory_files(out: Path) -> list[Path]:
    """The trajectory files of ``out`` (per chunk and ``best``)."""
    folder = Path(out) / TRAJECTORIES
    if not folder.is_dir():
        return []
    return sorted(f for f in folder.glob("*.parquet") if not f.name.startswith("."))


def verify_trajectories(out: str | Path, manifest: Mapping[str, Any] | None = None
                        ) -> dict[str, str]:
    """``{file name: reason}`` of every damaged trajectory file of ``out`` ({} if none).

    Each file is checked against its record (size, SHA-256, chunk index, spec hash); in a
    folder of format < 3 a file without a record need only read.
    """
    out = Path(out)
    if manifest is None:
        manifest = load_manifest(out)
    legacy = int(manifest.get("format", 1)) < 3
    spec_hash = manifest.get("spec_hash")
    listed = manifest.get("trajectories")  # the records of a finished sweep
    listed = dict(listed) if isinstance(listed, Mapping) else {}  # older runs: a bool
    problems = {name: "is missing" for name in listed
                if not (out / TRAJECTORIES / name).is_file()}
    for path in trajectory_files(out):
        record = _read_record(path) or listed.get(path.name)
        reason = check_chunk(path, record, legacy)
        if reason is None and record is not None:
            m = _CHUNK_RE.match(path.name)
            place = int(m.group(1)) if m else path.stem
            if record.get("chunk") not in (None, place):
                reason = f"is {record['chunk']}'s trajectory file by its record (copied)"
            elif spec_hash and record.get("spec_hash") not in (None, spec_hash):
                reason = "belongs to another sweep by its record"
        if reason is not None:
            problems[path.name] = reason
    return problems


def _damage_error(out: Path, problems: Mapping[int, str]) -> ValueError:
    names = [f"{CHUNKS}/{chunk_path(out, i).name} {why}" for i, why in problems.items()]
    shown = "; ".join(names[:5]) + (f"; and {len(names) - 5} more" if len(names) > 5 else "")
    return ValueError(f"{str(out)!r}: {len(names)} damaged chunk file(s): {shown}. Run "
                      f"`strider sweep SPEC --out {out}` again with the sweep's spec (a copy is "
                      f"{out / SPEC_FILE}) to recompute exactly these chunks")


def _verified_files(out: Path) -> list[Path]:
    """The chunk files of ``out``, each checked against its record.

    Raises:
        ValueError: a damaged or missing chunk, naming the files.
    """
    problems = verify_chunks(out, load_manifest(out))
    if problems:
        raise _damage_error(out, problems)
    return _chunk_files(out)


def set_aside(out: Path, paths: Iterable[Path]) -> Path | None:
    """Move those of ``paths`` (files inside ``out``) that exist into
    ``out/damaged/<UTC time>-<pid>/``, each at its path relative to ``out``, so that a
    resume that recomputes a damaged chunk loses nothing that was written (a chunk of
    another sweep copied in, a file cut short); returns that folder, or None where no file
    existed."""
    out = Path(out)
    stamp = now().replace(":", "").replace("-", "").replace("+", "_")
    folder = out / DAMAGED / f"{stamp}-{os.getpid()}"
    moved = False
    for path in paths:
        if not Path(path).exists():  # a missing chunk leaves no empty folder behind
            continue
        target = folder / Path(path).relative_to(out)
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.replace(path, target)
            moved = True
        except FileNotFoundError:
            continue
    return folder if moved else None


def remove_stale_temporaries(out: Path) -> int:
    """Delete temporary files left by killed writers; returns how many.

    Only call this while no other process writes into ``out``.
    """
    count = 0
    for folder in (Path(out), *(Path(out) / f for f in (CHUNKS, TRAJECTORIES, RUNS, RECORDS,
                                                          f"{RECORDS}/{TRAJECTORIES}"))):
        if folder.is_dir():
            for f in folder.glob(".*.tmp"):
                with contextlib.suppress(FileNotFoundError):
                    f.unlink()
                    count += 1
    return count


def chunk_index(path: Path) -> int | None:
    """The index in a ``chunk-00000012.parquet`` name (None for another name)."""
    m = _CHUNK_RE.match(Path(path).name)
    return int(m.group(1)) if m else None


def done_chunks(out: Path) -> set[int]:
    """Indices of the chunks whose results file exists."""
    folder = Path(out) / CHUNKS
    if not folder.is_dir():
        return set()
    return {int(m.group(1)) for f in os.listdir(folder) if (m := _CHUNK_RE.match(f))}


def _chunk_files(out: Path, folder: str = CHUNKS) -> list[Path]:
    base = Path(out) / folder
    if not base.is_dir():
        return []
    return sorted(base / f for f in os.listdir(base) if _CHUNK_RE.match(f))


def _failure_array(codes: np.ndarray) -> pa.DictionaryArray:
    return pa.DictionaryArray.from_arrays(pa.array(np.asarray(codes, dtype=np.int8)),
                                          pa.array(_LABELS))


def chunk_table(design_id: np.ndarray, params: Mapping[str, np.ndarray],
                metrics: Mapping[str, np.ndarray], failure: np.ndarray,
                meta: Mapping[str, Any], dtype: Any) -> pa.Table:
    """One chunk's results as an Arrow table (columns as in the module docstring).

    A parameter that has one value in the whole chunk is stored once, in the metadata
    (``constants``), not as a column; :func:`read_chunk` restores it.

    Args:
        design_id: ids, (R,) int.
        params: ``{name: (R,) or ()}`` for every name in ``PARAM_NAMES``; a scalar is a
            constant.
        metrics: ``{name: (R,)}`` for every name in ``METRIC_NAMES``.
        failure: failure codes, (R,) int.
        meta: bookkeeping stored under the ``strider`` metadata key.
        dtype: float dtype of the parameter and metric columns.
    """
    n = len(design_id)
    cols: dict[str, Any] = {"design_id": pa.array(np.asarray(design_id, dtype=np.int64))}
    constants: dict[str, float] = {}
    for name in PARAM_NAMES:
        value = np.asarray(params[name], dtype=dtype)
        if value.ndim == 0:
            constants[name] = float(value)
        elif n and np.all(value == value[0]):
            constants[name] = float(value[0])
        else:
            cols[name] = pa.array(np.broadcast_to(value, (n,)))
    for name in METRIC_NAMES:
        cols[name] = pa.array(np.asarray(metrics[name], dtype=dtype))
    valid = np.broadcast_to(valid_from_margins(
        {m: np.asarray(metrics[m], dtype=dtype) for m in MARGIN_NAMES}), (n,))
    cols["valid"] = pa.array(valid)
    cols["failure"] = _failure_array(failure)
    table = pa.table(cols)
    meta = {**meta, "valid": int(valid.sum()), "constants": constants,
            "dtype": np.dtype(dtype).name}
    # Python's JSON inside the Parquet file (an inf as Infinity): read by this package only,
    # and by its older versions too (a tagged inf in "constants" broke their resume)
    return table.replace_schema_metadata({META_KEY: json.dumps(meta).encode()})


def trajectory_table(design_id: np.ndarray, t: np.ndarray, q: np.ndarray, qd: np.ndarray,
                     foot: np.ndarray, valid: np.ndarray, dtype: Any,
                     force: np.ndarray | None = None,
                     phase: np.ndarray | None = None) -> pa.Table:
    """Kept trajectories in long format, valid samples only.

    Args:
        design_id: (R,) ids.
        t: sample times, (R, N) [s].
        q: link angles, (R, N, 4) [rad].
        qd: angular velocities, (R, N, 4) [rad/s].
        foot: swing-foot position, (R, N, 2) [m].
        valid: (R, N) bool, True up to the step's end.
        dtype: float dtype of the value columns.
        force: ground force on the swing foot (tangential, normal), (R, N, 2) [N]; with
            ``phase`` (R, N) int, adds :data:`CONTACT_COLUMNS` (liftoff mode).
    """
    valid = np.asarray(valid, dtype=bool)
    ids = np.broadcast_to(np.asarray(design_id, dtype=np.int64)[:, None], valid.shape)
    cols: dict[str, Any] = {"design_id": pa.array(ids[valid]),
                            "t": pa.array(np.asarray(t, dtype=dtype)[valid])}
    for i in range(4):
        cols[f"q{i + 1}"] = pa.array(np.asarray(q[..., i], dtype=dtype)[valid])
    for i in range(4):
        cols[f"qd{i + 1}"] = pa.array(np.asarray(qd[..., i], dtype=dtype)[valid])
    cols["foot_x"] = pa.array(np.asarray(foot[..., 0], dtype=dtype)[valid])
    cols["foot_y"] = pa.array(np.asarray(foot[..., 1], dtype=dtype)[valid])
    if force is not None and phase is not None:
        cols["force_t"] = pa.array(np.asarray(force[..., 0], dtype=dtype)[valid])
        cols["force_n"] = pa.array(np.asarray(force[..., 1], dtype=dtype)[valid])
        cols["contact_phase"] = pa.array(np.asarray(phase, dtype=np.int32)[valid])
    return pa.table(cols)


def _require_sweep(out: Path) -> Path:
    out = Path(out)
    if not (out / MANIFEST).is_file():
        hint = ""
        if _chunk_files(out):
            hint = (f"; its chunk files remain: run `strider sweep SPEC --out {out}` with the "
                    "sweep's spec to rebuild the manifest (the chunks that verify against "
                    "their records are kept, the others recomputed and kept in damaged/)")
        raise ValueError(f"{str(out)!r} is not a sweep results directory (no {MANIFEST}){hint}")
    return out


_MANIFEST_KEYS = ("axes", "chunk", "n_chunks")


def read_manifest(out: Path, required: Sequence[str] = _MANIFEST_KEYS) -> dict[str, Any]:
    """The manifest of ``out``, checked for the ``required`` keys.

    Raises:
        ValueError: no manifest, or a damaged one (naming it and the way out).
    """
    out = _require_sweep(Path(out))
    path = out / MANIFEST
    try:
        manifest = load_json(path.read_text())
        if not isinstance(manifest, dict):
            raise ValueError("not a JSON object")
        missing = [k for k in required if k not in manifest]
        if missing:
            raise ValueError(f"no {', '.join(missing)}")
    except (OSError, ValueError) as err:
        raise ValueError(
            f"{str(path)!r} is damaged ({err}); the chunk files keep their own metadata: run "
            f"`strider sweep SPEC --out {out}` with the sweep's spec to rebuild it (chunks "
            "that verify are kept)") from None
    return manifest


def load_manifest(out: str | Path) -> dict[str, Any]:
    """The manifest of a results directory (``"axes"``: the swept parameter names).

    Raises:
        ValueError: ``out`` holds no manifest, or a damaged one.
    """
    return read_manifest(Path(out))


def wipe(out: Path, names: Iterable[str] = (MANIFEST, SPEC_FILE, CHUNKS, TRAJECTORIES,
                                             RUNS, RECORDS)) -> None:
    """Delete a sweep's own files and folders from ``out`` (nothing else)."""
    for name in names:
        path = Path(out) / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()
