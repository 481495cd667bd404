"""The results folder's lifecycle before and after the chunks: create, check, repair or
rebuild the manifest, lock the folder for the run and agree on the missing chunks across
processes, and finish (best trajectories, the final manifest)."""

from __future__ import annotations

import math
import os
import shutil
import socket
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from strider_jax.core.config import Config
from strider_jax.core.design import Design
from strider_jax.core.provenance import provenance
from strider_jax.sweep import distributed, results, store
from strider_jax.sweep.estimate import PlanSize, is_large
from strider_jax.sweep.kernel import Kernel, auto_chunk
from strider_jax.sweep.lock import LOCK_FILE, FolderLock, join_run
from strider_jax.sweep.pipeline import Pipeline
from strider_jax.sweep.spec import SweepSpec

__all__ = ["Missing", "RunLock", "finalize", "plan", "plan_size", "preview", "reporter",
           "versions"]

_BEST_FILE = "best"


def versions() -> dict[str, str]:
    import platform

    import pyarrow

    import strider_jax

    code = provenance()
    return {"strider_jax": strider_jax.__version__, "strider_jax_commit": code["commit"],
            "strider_jax_dirty": code["dirty"], "strider_jax_source": code["source"],
            "jax": jax.__version__, "jaxlib": getattr(jax.lib, "__version__", jax.__version__),
            "numpy": np.__version__, "pyarrow": pyarrow.__version__,
            **{name: _installed(name) for name in ("scipy", "numba", "pandas")},
            "python": platform.python_version()}


def _installed(name: str) -> str | None:
    """The installed version of the distribution ``name`` (not imported), or None."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def reporter(quiet: bool) -> Callable[[str], None]:
    if quiet:
        return lambda msg: None
    return lambda msg: print(f"strider: {msg}", file=sys.stderr)


def _new_manifest(spec: SweepSpec, config: Config, spec_hash: str, chunk: int,
                  devices: Sequence[Any], info: distributed.ProcessInfo) -> dict[str, Any]:
    return {
        "format": store.FORMAT, "name": spec.name, "description": spec.description,
        "source": spec.source, "spec_hash": spec_hash, "axes": list(spec.axis_names),
        "n_designs": spec.n_designs, "chunk": chunk, "n_chunks": -(-spec.n_designs // chunk),
        "precision": config.precision.value,
        "config": config.to_dict(),
        "invalid": spec.invalid, "keep_trajectories": spec.trajectories, "best": spec.best,
        "spec": spec.normalized(), "versions": versions(),
        "created_on": {**distributed.describe(info, devices), "host": socket.gethostname()},
        "created": store.now(), "finished": None, "status": "incomplete", "counts": None,
    }


def _row_bytes(spec: SweepSpec, config: Config) -> int:
    """Results bytes per design, about: every metric and swept parameter in the sweep's
    float width, the id, ``valid`` and ``failure`` (Parquet compresses little of this)."""
    itemsize = np.dtype(config.dtype).itemsize
    from strider_jax.core.names import METRIC_NAMES

    return (len(METRIC_NAMES) + len(spec.axis_names)) * itemsize + 8 + 2


def plan_size(spec: SweepSpec, config: Config, chunk: int, n_chunks: int,
              missing: Sequence[int]) -> PlanSize:
    """The size of computing the chunks ``missing`` (a :class:`Missing`) of the plan."""
    designs = (missing.designs(chunk, spec.n_designs) if isinstance(missing, Missing)
               else len(missing) * chunk)
    return PlanSize(spec.n_designs, n_chunks, chunk, designs, len(missing),
                    designs * _row_bytes(spec, config))


def check_plan(out: Path, spec: SweepSpec, config: Config, chunk: int, designs_left: int,
               say: Callable[[str], None]) -> None:
    """Refuse a plan whose results would not fit on the disk of ``out``, or whose chunk
    would not fit in memory, before anything is written; say the size of a large one
    (:func:`strider_jax.sweep.estimate.is_large`).

    Raises:
        ValueError: naming the size and the limit.
    """
    from strider_jax.sweep.kernel import _BYTES_PER_DESIGN

    need = designs_left * _row_bytes(spec, config)
    where = next(p for p in (out, *out.resolve().parents) if p.exists())
    free = shutil.disk_usage(where).free
    if need > free:
        raise ValueError(
            f"the sweep does not fit: {designs_left:,} designs to compute need about "
            f"{need / 1e9:,.3g} GB of results ({_row_bytes(spec, config)} bytes per design); "
            f"{str(where)!r} has {free / 1e9:,.3g} GB free. Sweep fewer designs (a coarser "
            "grid or a smaller [sample] n) or choose another --out")
    itemsize = np.dtype(config.dtype).itemsize
    chunk_bytes = chunk * _BYTES_PER_DESIGN * itemsize // 8
    memory = _memory_bytes()
    if memory and chunk_bytes > memory // 2:
        raise ValueError(
            f"a chunk of {chunk:,} designs needs about {chunk_bytes / 1e9:,.3g} GB of memory; "
            f"at most half of this machine's {memory / 1e9:,.3g} GB: pass a smaller --chunk "
            "(or [run] chunk)")
    chunks_left = -(-designs_left // chunk)
    if is_large(designs_left, chunks_left):
        n_chunks = -(-spec.n_designs // chunk)
        say(f"large plan: {spec.n_designs:,} designs in {n_chunks:,} chunks of {chunk:,} "
            f"({designs_left:,} to compute, about {need / 1e9:,.3g} GB of results); timing "
            "a batch of its designs for the expected time")


def _memory_bytes() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _rebuild_manifest(out: Path, spec: SweepSpec, config: Config, spec_hash: str,
                      chunk: int | None, devices: Sequence[Any],
                      info: distributed.ProcessInfo, damage: Exception,
                      say: Callable[[str], None]) -> dict[str, Any]:
    """A new manifest for ``out`` from ``spec`` and the chunks that verify (their own
    metadata gives the spec hash and the chunk size); a damaged manifest is kept in
    ``damaged/`` (:func:`~strider_jax.sweep.store.set_aside`)."""
    sizes: set[int] = set()
    foreign: dict[Path, str] = {}  # chunk file -> its spec hash
    good = 0
    for path in store._chunk_files(out):
        if store.check_chunk(path, store._read_record(path)) is not None:
            continue  # _repair moves it to damaged/
        meta = results.chunk_meta(path)
        if meta.get("spec_hash") != spec_hash:
            foreign[path] = str(meta.get("spec_hash", "?"))[:12]
            continue
        index, start, stop = int(meta["chunk"]), int(meta["start"]), int(meta["stop"])
        sizes.add(start // index if index else stop - start)
        good += 1
    if foreign and not good:  # every chunk is another sweep's: likely the wrong spec
        names = ", ".join(p.name for p in list(foreign)[:5]) + (
            f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise ValueError(f"{str(out)!r}: its {store.MANIFEST} is missing or damaged and its "
                         f"chunk files ({names}) belong to another sweep (spec hash "
                         f"{', '.join(sorted(set(foreign.values())))} != {spec_hash[:12]}): "
                         "give that sweep's spec, or pass --force-new to discard them")
    for path, other in foreign.items():  # a few among this sweep's: set aside, recomputed
        kept = _set_aside_chunk(out, store.chunk_index(path))
        say(f"{store.CHUNKS}/{path.name} belongs to another sweep (spec hash {other}): "
            f"recomputing it{_kept_words(out, kept)}")
    if len(sizes) > 1:
        raise ValueError(f"{damage}; and its chunks disagree on the chunk size "
                         f"({sorted(sizes)}): pass --force-new to start over")
    size = sizes.pop() if sizes else (chunk or spec.chunk
                                      or auto_chunk(devices, config, spec.trajectories,
                                                    spec.n_designs))
    manifest = _new_manifest(spec, config, spec_hash, size, devices, info)
    manifest["rebuilt"] = store.now()
    kept = store.set_aside(out, (out / store.MANIFEST,))
    if kept is not None:
        say(f"the damaged {store.MANIFEST} is{_kept_words(out, kept)}")
    store.write_json(manifest, out / store.MANIFEST)
    if spec.text:
        (out / store.SPEC_FILE).write_text(spec.text)
    say(f"{store.MANIFEST} was damaged or missing; rebuilt it from the spec and {good} "
        "verified chunk(s)")
    return manifest


def _set_aside_chunk(out: Path, index: int) -> Path | None:
    """Move chunk ``index`` with its record and trajectory file into ``damaged/``
    (:func:`~strider_jax.sweep.store.set_aside`); the folder, or None where none existed."""
    path = store.chunk_path(out, index)
    return store.set_aside(out, (path, store.record_path(path),
                                 store.chunk_path(out, index, store.TRAJECTORIES)))


def _kept_words(out: Path, folder: Path | None) -> str:
    """`` (kept in damaged/<time>-<pid>/)`` for a message, or nothing."""
    return f" (kept in {folder.relative_to(out)}/)" if folder is not None else ""


def _repair(out: Path, manifest: dict[str, Any], say: Callable[[str], None]) -> None:
    """Move every damaged chunk of ``out`` (with its record and trajectory file) into
    ``damaged/`` (:func:`~strider_jax.sweep.store.set_aside`), so the run recomputes
    exactly those and nothing written is lost; a complete manifest goes back to
    incomplete."""
    problems = store.verify_chunks(out, manifest)
    n_chunks = int(manifest["n_chunks"])
    bad_trajectories = store.verify_trajectories(out, manifest)
    for name, why in bad_trajectories.items():
        path = out / store.TRAJECTORIES / name
        folder = store.set_aside(out, (path, store.record_path(path)))
        index = store.chunk_index(path)
        if index is None:
            say(f"{store.TRAJECTORIES}/{name} {why}: recomputing it{_kept_words(out, folder)}")
        elif index not in problems:
            problems[index] = f"has a trajectory file that {why}"
    for index, why in problems.items():
        name, kept = store.chunk_path(out, index).name, _set_aside_chunk(out, index)
        if index < n_chunks:
            say(f"{store.CHUNKS}/{name} {why}: recomputing it{_kept_words(out, kept)}")
        else:
            say(f"{store.CHUNKS}/{name} {why} and lies beyond the sweep: moved it"
                f"{_kept_words(out, kept)}")
    if (problems or bad_trajectories) and manifest.get("status") == "complete":
        manifest.update(status="incomplete", finished=None, counts=None)
        manifest.pop("chunks", None)
        manifest.pop("trajectories", None)
        store.write_json(manifest, out / store.MANIFEST)


def _remnant(path: Path) -> bool:
    """A file a run killed while creating its results directory may leave (no manifest
    yet): the lock, the spec copy and temporaries."""
    name = path.name
    return name in (LOCK_FILE, store.SPEC_FILE) or (name.startswith(".") and
                                                      name.endswith(".tmp"))


def _check_same_sweep(out: Path, manifest: dict[str, Any], spec_hash: str) -> None:
    if manifest.get("spec_hash") != spec_hash:
        raise ValueError(
            f"{str(out)!r} holds results of a different sweep ({manifest.get('name')!r}, "
            f"{manifest.get('precision')}, spec hash {manifest.get('spec_hash', '?')[:12]} "
            f"!= {spec_hash[:12]}); pass --force-new to discard them, or choose another --out")


def _note_other_code(out: Path, manifest: dict[str, Any], records: Mapping[int, Any],
                     say: Callable[[str], None]) -> None:
    """A resume by other code than wrote the folder's chunks so far (``provenance()
    ["source"]``, the package's source tree): said, and recorded in the manifest's
    ``resumed_by`` (the source, commit and time of each such resume), since where the model
    changed the chunks of the two differ (the spec hash does not cover the code)."""
    now = provenance()
    writers = [(manifest.get("versions") or {}).get("strider_jax_source"),
               *(r.get("strider_jax_source") for r in manifest.get("resumed_by", []))]
    last = writers[-1]
    by_chunk: dict[str, list[int]] = {}  # chunks whose records name other code than this
    for index, record in sorted(records.items()):  # the chunks' own records
        source = record.get("strider_jax_source")
        if source is not None and now["source"] is not None and source != now["source"]:
            by_chunk.setdefault(source, []).append(index)
    if now["source"] is None or ((last is None or now["source"] == last) and not by_chunk):
        return
    shown = "; ".join(f"{src[:12]}: chunk(s) {', '.join(map(str, ids[:8]))}"
                      + (f" and {len(ids) - 8} more" if len(ids) > 8 else "")
                      for src, ids in by_chunk.items())
    say(f"resuming {str(out)!r} with other code (strider_jax source {now['source'][:12]}; "
        f"the chunks so far: {shown or last[:12]}): where the model changed, chunks of the "
        "two differ; --force-new recomputes them all")
    manifest.setdefault("resumed_by", []).append(
        {"strider_jax_source": now["source"], "strider_jax_commit": now["commit"],
         "at": store.now(), "other_code_chunks": by_chunk})
    try:
        store.write_json(manifest, out / store.MANIFEST)
    except OSError as err:
        raise store.write_error(out / store.MANIFEST, err) from err


def _check_not_foreign(out: Path) -> None:
    if out.exists() and any(not _remnant(p) for p in out.iterdir()):
        raise ValueError(f"{str(out)!r} exists and is not a sweep results directory (no "
                         f"{store.MANIFEST}); choose another --out")


def preview(out: Path, spec: SweepSpec, config: Config, spec_hash: str, chunk: int | None,
            devices: Sequence[Any], force_new: bool) -> tuple[int, int, Missing]:
    """What :func:`plan` would plan, read only (``strider sweep --plan-only``): (chunk,
    n_chunks, missing chunks); no lock is taken and nothing is written or repaired (the
    chunks present count as done, unverified).

    Raises:
        ValueError: as the run would refuse: another sweep's or a non-results folder, a
            damaged manifest, a plan too big for the disk or memory.
    """
    ours = (out / store.MANIFEST).is_file() or bool(store._chunk_files(out))
    if ours and not force_new:
        manifest = store.read_manifest(out, ("spec_hash", "n_designs", "chunk", "n_chunks",
                                              "axes"))
        _check_same_sweep(out, manifest, spec_hash)
        size, n = int(manifest["chunk"]), int(manifest["n_chunks"])
        done = np.array(sorted(i for i in store.done_chunks(out) if i < n), np.int64)
    else:
        if not ours:
            _check_not_foreign(out)
        size = chunk or spec.chunk or auto_chunk(devices, config, spec.trajectories,
                                                 spec.n_designs)
        n, done = -(-spec.n_designs // size), np.zeros(0, np.int64)
    missing = Missing(n, done)
    check_plan(out, spec, config, size, missing.designs(size, spec.n_designs), lambda m: None)
    return size, n, missing


def _prepare(out: Path, spec: SweepSpec, config: Config, spec_hash: str, chunk: int | None,
             devices: Sequence[Any], info: distributed.ProcessInfo, force_new: bool,
             quiet: bool) -> tuple[int, int]:
    """Check, repair or create the results directory (process 0 only, under the folder's
    lock); returns (chunk, n_chunks)."""
    say = reporter(quiet)
    manifest_path = out / store.MANIFEST
    ours = manifest_path.is_file() or bool(store._chunk_files(out))
    if ours and force_new:
        store.wipe(out)
    elif ours:
        try:
            manifest = store.read_manifest(out, ("spec_hash", "n_designs", "chunk",
                                                   "n_chunks", "axes"))
        except ValueError as err:
            manifest = _rebuild_manifest(out, spec, config, spec_hash, chunk, devices, info,
                                         err, say)
        _check_same_sweep(out, manifest, spec_hash)
        records = store.chunk_records(out)
        _note_other_code(out, manifest, records, say)
        left = spec.n_designs - sum(int(r.get("rows", 0)) for r in records.values())
        check_plan(out, spec, config, int(manifest["chunk"]), max(left, 0), say)
        removed = store.remove_stale_temporaries(out)
        if chunk is not None and chunk != manifest["chunk"]:
            say(f"resuming with the directory's chunk size {manifest['chunk']} "
                f"(--chunk {chunk} ignored)")
        if removed:
            say(f"removed {removed} unfinished temporary file(s)")
        _repair(out, manifest, say)
        return int(manifest["chunk"]), int(manifest["n_chunks"])
    else:
        _check_not_foreign(out)
    chunk = chunk or spec.chunk or auto_chunk(devices, config, spec.trajectories,
                                              spec.n_designs)
    check_plan(out, spec, config, chunk, spec.n_designs, say)
    out.mkdir(parents=True, exist_ok=True)
    store.remove_stale_temporaries(out)  # of a run killed while creating the folder
    if spec.text:
        (out / store.SPEC_FILE).write_text(spec.text)
    manifest = _new_manifest(spec, config, spec_hash, chunk, devices, info)
    try:
        store.write_json(manifest, manifest_path)
    except OSError as err:
        raise store.write_error(manifest_path, err) from err
    return chunk, int(manifest["n_chunks"])


class RunLock:
    """This process's hold on the results folder: process 0 the folder lock, every other
    process of a distributed run its member lock (:mod:`strider_jax.sweep.lock`)."""

    def __init__(self, held: Any = None) -> None:
        self.held = held

    def release(self) -> None:
        if self.held is not None:
            self.held.release()
            self.held = None


def plan(out: Path, spec: SweepSpec, config: Config, spec_hash: str, chunk: int | None,
          devices: Sequence[Any], info: distributed.ProcessInfo, force_new: bool,
          quiet: bool) -> tuple[int, int, Missing, RunLock]:
    """Every process: (chunk, n_chunks, missing chunks, lock) as seen by process 0.

    Process 0 takes the folder's lock and prepares the folder; the run token is broadcast
    and the other processes join the lock before the list of missing chunks is broadcast
    (so process 0 cannot finish and release before they hold their member locks).
    """
    header = np.zeros(4, np.int64)
    error: Exception | None = None
    run_lock = RunLock()
    if info.index == 0:
        try:
            run_lock.held = FolderLock(out, quiet=quiet).acquire()
            c, n = _prepare(out, spec, config, spec_hash, chunk, devices, info, force_new, quiet)
            header[:] = (0, c, n, run_lock.held.token)
        except Exception as err:  # tell the other processes before raising
            run_lock.release()
            error, header[0] = err, 1
        except BaseException:  # Ctrl-C while preparing
            run_lock.release()
            raise
    header = distributed.broadcast(header, info)
    if header[0]:
        raise error or ValueError(f"process 0 refused {str(out)!r}; see its output")
    c, n = int(header[1]), int(header[2])
    if info.index != 0:
        try:
            run_lock.held = join_run(out, int(header[3]), info.index)
        except Exception as err:  # raised after the broadcast below: nobody waits on us
            error = err
    count = np.zeros(1, np.int64)
    done = np.zeros(0, np.int64)
    if info.index == 0:
        try:
            done = np.array(sorted(i for i in store.done_chunks(out) if i < n), np.int64)
            count[0] = len(done)
        except BaseException:
            run_lock.release()
            raise
    count = distributed.broadcast(count, info)
    if info.index != 0:
        done = np.zeros(int(count[0]), np.int64)
    done = distributed.broadcast(done, info) if int(count[0]) else done
    if error is not None:
        raise error
    return c, n, Missing(n, done), run_lock


class Missing(Sequence[int]):
    """The chunks ``0..n-1`` not in ``done``, ascending, without listing them: memory
    grows with the chunk files present, not with the plan (a 1e12-design plan has
    1e8-1e9 chunks); ``missing[k::step]`` is another lazy :class:`Missing`.
    """

    def __init__(self, n: int, done: np.ndarray, start: int = 0, step: int = 1) -> None:
        self.n, self.done = int(n), np.asarray(done, np.int64)
        self.start, self.step = int(start), int(step)

    def _total(self) -> int:
        return self.n - len(self.done)

    def __len__(self) -> int:
        return len(range(self.start, self._total(), self.step))

    def _at(self, k: int) -> int:
        """The ``k``-th missing chunk of the whole plan (binary search over ``done``)."""
        # the answer i satisfies i - (number of done <= i) == k
        lo, hi = k, k + len(self.done)
        while lo < hi:
            mid = (lo + hi) // 2
            if mid - int(np.searchsorted(self.done, mid, side="right")) < k:
                lo = mid + 1
            else:
                hi = mid
        return lo

    def __getitem__(self, key: Any) -> Any:
        if isinstance(key, slice):
            start, _, step = key.indices(len(self))
            if key.stop is not None or step < 1:
                return [self[k] for k in range(*key.indices(len(self)))]
            return Missing(self.n, self.done, self.start + start * self.step, self.step * step)
        k = range(self.start, self._total(), self.step)[key]
        return self._at(k)

    def __iter__(self) -> Any:
        done = set(self.done.tolist())
        k = 0
        for i in range(self.n):
            if i in done:
                continue
            if k >= self.start and (k - self.start) % self.step == 0:
                yield i
            k += 1

    def designs(self, chunk: int, n_designs: int) -> int:
        """Designs in these chunks (the last chunk of the plan may be short)."""
        total = len(self) * chunk
        if len(self) and self[len(self) - 1] == self.n - 1:
            total -= self.n * chunk - n_designs
        return total


def _best_trajectories(out: Path, spec: SweepSpec, config: Config, base: Design,
                       devices: Sequence[Any]) -> int:
    """Re-run the best ``spec.best`` designs keeping trajectories (``trajectories/best``);
    returns how many were re-run (0 when the file exists)."""
    path = store.chunk_path(out, 0, store.TRAJECTORIES).with_name(f"{_BEST_FILE}.parquet")
    if path.exists() or not spec.best:
        return 0
    top = results.top_designs(out, spec.best, "cost")
    if top.empty:
        return 0
    names = tuple(spec.axis_names)
    batch = max(8, 2 ** math.ceil(math.log2(len(top))))  # few distinct shapes to compile
    kernel = Kernel(config, names, devices, batch, trajectories=True)
    pipe = Pipeline(kernel, base, spec.invalid)
    ids = top["design_id"].to_numpy()
    order = np.argsort(ids)
    cols = {n: top[n].to_numpy()[order] for n in names}
    batch = pipe.dispatch(-1, 0, ids[order], cols)
    data = pipe.collect(batch)
    try:
        store.write_trajectories(pipe.trajectory_table(batch, data), path, _BEST_FILE,
                                 store.load_manifest(out)["spec_hash"])
    except OSError as err:
        raise store.write_error(path, err) from err
    return len(ids)


def finalize(out: Path, spec: SweepSpec, config: Config, base: Design, n_chunks: int,
             devices: Sequence[Any]) -> tuple[bool, int, float]:
    """If every chunk is done: best trajectories and the final manifest. Returns (done,
    designs re-run for their trajectories, the time that took [s])."""
    if len(store.done_chunks(out)) < n_chunks:
        return False, 0, 0.0
    t0 = time.perf_counter()
    n_best = _best_trajectories(out, spec, config, base, devices)
    best_s = time.perf_counter() - t0 if n_best else 0.0
    manifest = store.load_manifest(out)
    if manifest.get("status") != "complete":
        engines = sorted({r["engine"] for r in results.runs(out) if r.get("engine")})
        manifest.update(status="complete", finished=store.now(),
                        counts=results.failure_counts(out),
                        chunks={str(i): r for i, r in store.chunk_records(out).items()},
                        trajectories=store.trajectory_records(out),
                        engines=engines)  # the loops that ran (config.engine may be auto)
        try:
            store.write_json(manifest, out / store.MANIFEST)
        except OSError as err:
            raise store.write_error(out / store.MANIFEST, err) from err
    return True, n_best, best_s
