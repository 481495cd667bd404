"""A sweep plan's size and expected time, said before any chunk runs.

A plan is *large* (:func:`is_large`) when at least :data:`LARGE_PLAN` designs in at least
:data:`LARGE_CHUNKS` chunks are left to compute; ``strider sweep`` then says its size
(designs, chunks, bytes of results) before anything is written, and its expected time
before the first chunk runs. ``strider sweep --plan-only`` says both for any plan and
stops (nothing is written).

The expected time comes from a pilot (:func:`run_pilot`) on the run's own compiled
kernel: one kernel batch of the plan's own designs, taken as :data:`PILOT_SEGMENTS` runs
of consecutive ids spread evenly over the plan (designs that break a parameter rule left
out, as the run leaves them out or refuses them). The batch is dispatched twice: the
first call compiles and is discarded, the second is timed. Since every chunk is one such
batch (short chunks are padded), the expected time is ``chunks to compute x the timed
batch's wall time``; the Parquet writes run beside the computation and are not in it.
Nothing of the pilot is written; it costs the compile the run needs anyway and two
batches (at most a tenth of a large plan's ``LARGE_CHUNKS``).

Host-only bookkeeping (NumPy); the pilot calls the pipeline it is given.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from strider_jax.core.params import invalid_rows

if TYPE_CHECKING:
    from strider_jax.sweep.axes import DesignSpace
    from strider_jax.sweep.pipeline import Pipeline

__all__ = ["LARGE_CHUNKS", "LARGE_PLAN", "PILOT_SEGMENTS", "Estimate", "Pilot", "PlanSize",
           "format_duration", "is_large", "pilot_ranges", "run_pilot"]

LARGE_PLAN = 10**6
"""Designs left to compute from which a plan is large (with :data:`LARGE_CHUNKS`)."""

LARGE_CHUNKS = 20
"""Chunks left to compute from which a plan is large (with :data:`LARGE_PLAN`): the pilot's
two batches then cost at most a tenth of the run."""

PILOT_SEGMENTS = 8
"""Runs of consecutive design ids the pilot batch is taken from, spread over the plan."""


def is_large(designs: int, chunks: int) -> bool:
    """Whether a plan with ``designs`` in ``chunks`` left to compute is large."""
    return designs >= LARGE_PLAN and chunks >= LARGE_CHUNKS


@dataclass(frozen=True)
class PlanSize:
    """What a run (one process) has to compute.

    Attributes:
        n_designs: designs in the plan.
        n_chunks: chunks in the plan.
        chunk: designs per chunk.
        designs: design ids this process has left to compute.
        chunks: chunks this process has left to compute.
        bytes: results those designs write, about [B].
    """

    n_designs: int
    n_chunks: int
    chunk: int
    designs: int
    chunks: int
    bytes: int

    def text(self) -> str:
        return (f"{_count(self.n_designs, 'design')} in {_count(self.n_chunks, 'chunk')} of "
                f"{self.chunk:,} ({_count(self.designs, 'design')} in "
                f"{_count(self.chunks, 'chunk')} to compute, about {_gb(self.bytes)} of "
                "results)")


@dataclass(frozen=True)
class Pilot:
    """One timed kernel batch of a plan's designs.

    Attributes:
        designs: the plan's designs in the batch (the rest of the batch is padding).
        batch: rows of the kernel batch (a chunk's compute).
        batch_s: wall time of the timed batch, dispatch to collected [s].
        compile_s: the first (compiling) call's time less ``batch_s`` [s].
    """

    designs: int
    batch: int
    batch_s: float
    compile_s: float


@dataclass(frozen=True)
class Estimate:
    """A plan's size and, where a pilot ran, its expected time.

    Attributes:
        size: the plan's size.
        pilot: the timed batch (None: no pilot, see ``source``).
        source: where the expected time comes from (``"pilot"``), or why there is none.
    """

    size: PlanSize
    pilot: Pilot | None
    source: str

    @property
    def expected_s(self) -> float | None:
        """``size.chunks * pilot.batch_s`` [s] (compute; writes run beside it)."""
        return None if self.pilot is None else self.size.chunks * self.pilot.batch_s

    @property
    def designs_per_s(self) -> float | None:
        s = self.expected_s
        return None if s is None or s <= 0 else self.size.designs / s

    def to_dict(self) -> dict[str, Any]:
        """The ``estimate`` of ``strider sweep --json``."""
        return {**asdict(self.size), "expected_s": self.expected_s,
                "designs_per_s": self.designs_per_s, "source": self.source,
                "pilot": asdict(self.pilot) if self.pilot else None, "text": self.text()}

    def text(self) -> str:
        """``expected 3 h 10 min at 880 designs/s, measured on 64 designs of this plan
        (...)`` (or why there is no expected time)."""
        p, rate, s = self.pilot, self.designs_per_s, self.expected_s
        if p is None or s is None:
            return f"no expected time: {self.source}"
        speed = f"{rate:,.0f}" if rate is not None and rate >= 10 else f"{rate or 0:.3g}"
        return (f"expected {format_duration(s)} at {speed} designs/s, measured on "
                f"{p.designs:,} designs of this plan (one kernel batch of {p.batch:,} in "
                f"{p.batch_s:.3g} s, after {p.compile_s:.3g} s compiling; the writes run "
                "beside it)")


def _count(n: int, word: str) -> str:
    return f"{n:,} {word}{'' if n == 1 else 's'}"


def _gb(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:,.3g} {unit}"
    return f"{n} B"


def format_duration(seconds: float) -> str:
    """``"45 s"``, ``"12 min"``, ``"3 h 10 min"``, ``"2 d 4 h"``."""
    s = max(float(seconds), 0.0)
    if s < 60:
        return f"{s:.2g} s" if s < 10 else f"{s:.0f} s"
    minutes = round(s / 60)
    if minutes < 60:
        return f"{minutes} min"
    hours, minutes = divmod(minutes, 60)
    if hours < 48:
        return f"{hours} h {minutes} min" if minutes else f"{hours} h"
    days, hours = divmod(hours, 24)
    return f"{days:,} d {hours} h" if hours else f"{days:,} d"


def pilot_ranges(n_designs: int, batch: int, segments: int = PILOT_SEGMENTS
                 ) -> list[tuple[int, int]]:
    """``min(segments, batch)`` disjoint id ranges ``[start, stop)`` of ``batch`` ids in
    all, spread evenly over ``0..n_designs-1`` (the first ``batch`` ids when the plan has
    fewer than twice as many)."""
    if n_designs <= 2 * batch:
        return [(0, min(n_designs, batch))]
    k = max(1, min(segments, batch))
    sizes = [batch // k + (i < batch % k) for i in range(k)]
    starts = np.linspace(0, n_designs - sizes[0], k).round().astype(np.int64).tolist()
    return [(a, a + m) for a, m in zip(starts, sizes, strict=True)]


def run_pilot(pipe: Pipeline, space: DesignSpace, n_designs: int,
              stopped: Callable[[], bool] = lambda: False) -> Pilot | None:
    """Time one kernel batch of the plan's designs (:func:`pilot_ranges`) on ``pipe``.

    Returns:
        The pilot, or None when every pilot design breaks a parameter rule or ``stopped()``
        turned true after the compiling call.
    """
    batch = pipe.kernel.batch
    names = pipe.kernel.names
    ranges = pilot_ranges(n_designs, batch)
    parts = [space.columns(a, b) for a, b in ranges]
    ids = np.concatenate([np.arange(a, b, dtype=np.int64) for a, b in ranges])
    cols = {n: np.concatenate([np.asarray(p[n]) for p in parts]) for n in names}
    bad, _ = invalid_rows(cols, pipe.base.get)
    keep = np.flatnonzero(~bad)[:batch]
    if not len(keep):
        return None
    ids, cols = ids[keep], {n: c[keep] for n, c in cols.items()}
    t0 = time.perf_counter()
    pipe.collect(pipe.dispatch(-1, int(ids[0]), ids, cols))
    first = time.perf_counter() - t0
    if stopped():
        return None
    t0 = time.perf_counter()
    pipe.collect(pipe.dispatch(-1, int(ids[0]), ids, cols))
    batch_s = time.perf_counter() - t0
    return Pilot(len(ids), batch, batch_s, max(first - batch_s, 0.0))
