"""Run (or resume) a sweep: the chunk loop of :func:`run_sweep`.

Only the chunks missing from the results folder are computed (:mod:`strider_jax.sweep.folder`
prepares it); each is dispatched to the kernel while the previous one is collected, and
written by a pool of writer threads; Ctrl-C stops after the chunks in flight.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.sweep import distributed, results, store
from strider_jax.sweep.estimate import Estimate, PlanSize, is_large, run_pilot
from strider_jax.sweep.folder import RunLock, finalize, plan, plan_size, preview, reporter
from strider_jax.sweep.kernel import Kernel, select_devices
from strider_jax.sweep.pipeline import Batch, Pipeline
from strider_jax.sweep.spec import SweepSpec, load_spec
from strider_jax.sweep.summary import SweepSummary

__all__ = ["run_sweep"]


TERM_GRACE_S = 8.0
"""Seconds a run may take after SIGTERM to finish the chunks in flight (a compile or a
long chunk can hold the main thread) before it records itself, releases its lock and
exits 143; finished chunks are kept either way."""


class _Stopper:
    """Turns SIGINT/SIGTERM into 'stop after the chunks in flight' (twice: abort); after
    SIGTERM a timer ends the process within :data:`TERM_GRACE_S` (``abort()`` first)."""

    def __init__(self, quiet: bool, abort: Callable[[], None] | None = None) -> None:
        self.event = threading.Event()
        self.quiet = quiet
        self.abort = abort
        self._old: dict[int, Any] = {}
        self._timer: threading.Timer | None = None

    def _handle(self, signum: int, frame: Any) -> None:
        if signum == signal.SIGTERM and self._timer is None:
            self._timer = threading.Timer(TERM_GRACE_S, self._expire)
            self._timer.daemon = True
            self._timer.start()
        if self.event.is_set():
            raise KeyboardInterrupt
        self.event.set()
        print("\nstrider: stopping after the chunks in flight (Ctrl-C again to abort now)",
              file=sys.stderr)

    def _expire(self) -> None:
        print(f"strider: still busy {TERM_GRACE_S:g} s after SIGTERM: exiting now (finished "
              "chunks are kept; run the same `strider sweep` again to resume)",
              file=sys.stderr, flush=True)
        try:
            if self.abort is not None:
                self.abort()
        finally:
            os._exit(128 + signal.SIGTERM)

    def __enter__(self) -> _Stopper:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._timer is not None:
            self._timer.cancel()
        for sig, old in self._old.items():
            signal.signal(sig, old)


def run_sweep(spec_or_path: SweepSpec | str | Path, out_dir: str | Path, *,
              precision: str | None = None, chunk: int | None = None,
              devices: int | Sequence[Any] | None = None, quiet: bool = False,
              force_new: bool = False, writers: int = 2,
              plan_only: bool = False) -> SweepSummary:
    """Run (or resume) a sweep into ``out_dir``.

    Only the chunks missing from ``out_dir`` are computed. With several processes
    (:func:`strider_jax.sweep.distributed.initialize` first) each computes its share. A
    large plan (:func:`strider_jax.sweep.estimate.is_large`) says its size before anything
    is written and its expected time, from a timed pilot batch of its own designs, before
    the first chunk runs (:mod:`strider_jax.sweep.estimate`).

    Args:
        spec_or_path: a :class:`SweepSpec` or the path of a spec file.
        out_dir: the results directory (created if needed).
        precision: ``"f32"`` or ``"f64"``, overriding the spec.
        chunk: designs per chunk for a new directory (default: the spec's, else
            :func:`auto_chunk`); a resumed directory keeps its own.
        devices: local devices to shard over (None: all; N: the first N).
        quiet: no progress bar and no messages.
        force_new: discard any results in ``out_dir`` and start over.
        writers: Parquet writer threads.
        plan_only: say the plan's size and expected time (the pilot runs whatever the
            plan's size), then stop: no lock, nothing written (``strider sweep
            --plan-only``).

    Returns:
        A :class:`SweepSummary` of the directory and this run (``estimate``: the plan's
        size and expected time, where said).

    The folder is locked for the run (:mod:`strider_jax.sweep.lock`); every chunk
    present is checked against its record first, and damaged ones are recomputed; a
    damaged manifest is rebuilt from the spec and the chunks that verify.

    Raises:
        ValueError: an invalid spec, ``f64`` without x64, a bad ``devices`` count,
            ``out_dir`` holding another sweep (without ``force_new``) or other files, or
            in use by another run (:class:`~strider_jax.sweep.lock.FolderInUse`).
        OSError: a chunk could not be written (e.g. ENOSPC); finished chunks are kept.
    """
    call_t0 = time.perf_counter()
    spec = spec_or_path if isinstance(spec_or_path, SweepSpec) else load_spec(spec_or_path)
    if spec.sample is not None and spec.sample.method == "valid":
        if plan_only:
            raise ValueError("--plan-only: a [sample] method = \"valid\" sweep chooses its "
                             "designs round by round from the results so far; its size is "
                             f"[sample] n = {spec.sample.n:,} designs")
        from strider_jax.sweep.sampling import run_valid_sweep

        return run_valid_sweep(spec, out_dir, precision=precision, devices=devices,
                               quiet=quiet, force_new=force_new)
    config = spec.config(precision)
    config.check_runtime()
    if chunk is not None and chunk < 1:
        raise ValueError(f"--chunk = {chunk} is invalid; allowed: integer >= 1")
    base = spec.base_design(precision)
    devs = select_devices(devices)
    info = distributed.process_info()
    out = Path(out_dir)
    spec_hash = spec.hash(precision)
    if plan_only:
        chunk_size, n_chunks, missing = preview(out, spec, config, spec_hash, chunk, devs,
                                                force_new)
        run_lock = RunLock()
    else:
        chunk_size, n_chunks, missing, run_lock = plan(out, spec, config, spec_hash, chunk,
                                                        devs, info, force_new, quiet)
    try:
        mine = missing[info.index::info.count]
        names = tuple(spec.axis_names)
        kernel = Kernel(config, names, devs, chunk_size, trajectories=spec.trajectories)
        pipe = Pipeline(kernel, base, spec.invalid, spec.robust, spec.tolerances)
        size = plan_size(spec, config, chunk_size, n_chunks, mine)
        large = is_large(missing.designs(chunk_size, spec.n_designs), len(missing))
        label = f"{spec.name} {info.label}".strip()
        if plan_only:
            estimate = _estimate(pipe, spec, size)
            return _summary(out, spec, spec_hash, config, names, devs, info, kernel, size,
                            call_t0, _Done(), 0.0, estimate, plan_only=True)
        meta = {"spec_hash": spec_hash, "precision": config.precision.value}
        started, t0 = store.now("microseconds"), time.perf_counter()
        done = _Done()
        estimate: Estimate | None = None

        def record(error: str | None = None) -> float:
            """This run's record (also of a failed or aborted run, best effort then)."""
            elapsed = time.perf_counter() - t0
            interrupted = error is not None or (done.stopped and done.chunks < len(mine))
            try:
                return _write_run_record(out, started, info, devs, chunk_size, done.chunks,
                                         done.designs, elapsed, done.first_chunk_s,
                                         interrupted, kernel.compile_count,
                                         config.precision.value, error,
                                         estimate.to_dict() if estimate else None,
                                         kernel.engine)
            except OSError:
                if error is None:
                    raise
                return 0.0

        def abort() -> None:  # SIGTERM's grace period is over
            record("terminated (SIGTERM) before the chunks in flight finished")
            run_lock.release()

        try:
            with _Stopper(quiet, abort) as stopper:
                if large and mine:
                    estimate = _estimate(pipe, spec, size, stopper.event.is_set)
                    if not stopper.event.is_set():
                        reporter(quiet)(f"{label}: {estimate.text()}; Ctrl-C stops after "
                                        "the chunks in flight, and the same command resumes")
                if not stopper.event.is_set():
                    _compute_chunks(pipe, spec, out, mine, chunk_size, meta, writers, quiet,
                                    label, size.designs, t0, done, stopper)
                done.stopped = stopper.event.is_set()
        except BaseException as err:
            record(f"{type(err).__name__}: {err}")
            raise
        elapsed = time.perf_counter() - t0
        interrupted = done.stopped and done.chunks < len(mine)
        rate = record()
        try:
            complete, n_best, best_s = (False, 0, 0.0) if interrupted else finalize(
                out, spec, config, base, n_chunks, devs)
        except BaseException as err:  # e.g. a full disk writing the best trajectories
            record(f"{type(err).__name__}: {err}")
            raise
        return _summary(out, spec, spec_hash, config, names, devs, info, kernel, size,
                        call_t0, done, elapsed, estimate, rate=rate, complete=complete,
                        interrupted=interrupted, n_best=n_best, best_s=best_s)
    finally:
        run_lock.release()


def _estimate(pipe: Pipeline, spec: SweepSpec, size: PlanSize,
              stopped: Callable[[], bool] = lambda: False) -> Estimate:
    """The plan's size and expected time from a pilot batch on ``pipe``."""
    pilot = run_pilot(pipe, spec.space, spec.n_designs, stopped) if size.chunks else None
    why = ("pilot" if pilot is not None else "nothing left to compute" if not size.chunks
           else "stopped before the pilot finished" if stopped()
           else "every pilot design breaks a parameter rule")
    return Estimate(size, pilot, why)


def _summary(out: Path, spec: SweepSpec, spec_hash: str, config: Any, names: tuple[str, ...],
             devs: Sequence[Any], info: distributed.ProcessInfo, kernel: Kernel,
             size: PlanSize, call_t0: float, done: _Done, elapsed: float,
             estimate: Estimate | None, *,
             rate: float = 0.0, complete: bool | None = None, interrupted: bool = False,
             n_best: int = 0, best_s: float = 0.0, plan_only: bool = False) -> SweepSummary:
    """The :class:`SweepSummary` of the folder and this run (a plan-only run reads the
    folder's counts if it has any)."""
    counts = (results.failure_counts(out) if (out / store.MANIFEST).is_file()
              else {"chunks": 0, "rows": 0, "invalid": 0, "invalid_by": {}, "valid": 0,
                    "failures": {}})
    if complete is None:
        complete = counts["chunks"] >= size.n_chunks
    best = results.top_designs(out, 5) if counts["rows"] else pd.DataFrame()
    return SweepSummary(
        out_dir=str(out), name=spec.name, spec_hash=spec_hash,
        precision=config.precision.value, axes=names, n_designs=spec.n_designs,
        chunk=size.chunk, n_chunks=size.n_chunks,
        chunks_done=counts["chunks"], rows=counts["rows"],
        invalid=counts["invalid"], invalid_by=counts["invalid_by"],
        valid=counts["valid"], failures=counts["failures"], computed_chunks=done.chunks,
        computed_designs=done.designs, elapsed_s=elapsed,
        designs_per_s=rate, complete=complete,
        interrupted=interrupted, devices=tuple(str(d) for d in devs),
        process_index=info.index, process_count=info.count,
        compile_count=kernel.compile_count, best_trajectories=n_best,
        best_trajectories_s=best_s, total_s=time.perf_counter() - call_t0, best=best,
        estimate=estimate, plan_only=plan_only,
    )


@dataclass
class _Done:
    """What the chunk loop of one process got through."""

    chunks: int = 0
    designs: int = 0
    first_chunk_s: float | None = None
    stopped: bool = False


def _compute_chunks(pipe: Pipeline, spec: SweepSpec, out: Path, mine: Sequence[int],
                    chunk_size: int, meta: dict[str, Any], writers: int, quiet: bool,
                    label: str, n_mine: int, t0: float, done: _Done,
                    stopper: _Stopper) -> _Done:
    """Dispatch this process's chunks ``mine`` one after another, collect each while the
    next computes and write it on a pool of ``writers`` threads (a progress bar of
    ``n_mine`` designs), counting in ``done``; ``stopper`` (Ctrl-C, SIGTERM) stops it after
    the chunks in flight."""
    from tqdm.auto import tqdm

    bar = tqdm(total=n_mine, unit="designs", unit_scale=True, desc=label, disable=quiet,
               dynamic_ncols=True, smoothing=0.1)
    pending: deque[Batch] = deque()
    writes: deque[tuple[Future[None], int]] = deque()
    space = spec.space

    def write(batch: Batch, data: dict[str, Any]) -> None:
        path = store.chunk_path(out, batch.index, store.TRAJECTORIES)
        try:
            if spec.trajectories and data["rows"]:
                store.write_trajectories(pipe.trajectory_table(batch, data), path,
                                         batch.index, meta["spec_hash"])
            path = store.chunk_path(out, batch.index)
            store.write_chunk(pipe.table(batch, data, meta), path)
        except OSError as err:
            raise store.write_error(path, err) from err

    def drain(limit: int) -> None:
        while writes and (len(writes) > limit or writes[0][0].done()):
            future, n = writes.popleft()
            future.result()
            done.chunks += 1
            done.designs += n
            if done.first_chunk_s is None:
                done.first_chunk_s = time.perf_counter() - t0
            bar.update(n)

    with ThreadPoolExecutor(max_workers=writers) as pool:
        try:
            for index in mine:
                if stopper.event.is_set():
                    break
                start = index * chunk_size
                stop = min(start + chunk_size, spec.n_designs)
                ids = np.arange(start, stop, dtype=np.int64)
                pending.append(pipe.dispatch(index, start, ids, space.columns(start, stop)))
                while len(pending) > 1:
                    batch = pending.popleft()
                    writes.append((pool.submit(write, batch, pipe.collect(batch)),
                                   batch.stop - batch.start))
                    drain(2 * writers)
            while pending:
                batch = pending.popleft()
                writes.append((pool.submit(write, batch, pipe.collect(batch)),
                               batch.stop - batch.start))
            drain(0)
        finally:
            bar.close()
    return done


def _write_run_record(out: Path, started: str, info: distributed.ProcessInfo,
                      devs: Sequence[Any], chunk_size: int, computed_chunks: int,
                      computed_designs: int, elapsed: float, first_chunk_s: float | None,
                      interrupted: bool, compile_count: int, precision: str,
                      error: str | None = None,
                      estimate: dict[str, Any] | None = None,
                      engine: str | None = None) -> float:
    """Write this process's record of the run to ``runs/`` (``error``: why a failed run
    ended; ``estimate``: the expected time said before the run; ``engine``: the time loop
    that ran the last batch, :attr:`~strider_jax.sweep.kernel.Kernel.engine`); returns its
    designs/s.
    Written again under the same name when a later stage of the run fails."""
    rate = computed_designs / elapsed if elapsed > 0 else 0.0
    store.write_run_record(out, started, {
        **distributed.describe(info, devs), "chunk": chunk_size,
        "chunks_computed": computed_chunks, "designs_computed": computed_designs,
        "elapsed_s": elapsed, "first_chunk_s": first_chunk_s, "designs_per_s": rate,
        "interrupted": interrupted, "compile_count": compile_count, "precision": precision,
        "engine": engine, "error": error, "estimate": estimate})
    return rate
