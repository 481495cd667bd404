"""Several processes (hosts) on one sweep, on JAX's own distributed runtime.

Each process runs :func:`initialize` (``jax.distributed.initialize``: auto-detected under
SLURM and Open MPI, explicit coordinator address, process count and id otherwise) and then
the same :func:`~strider_jax.sweep.run_sweep` into the same results directory on a shared
file system. Process 0 alone takes the folder's lock, checks (verifying every chunk) or
creates the directory and lists the chunks still missing; its run token is broadcast and
every other process joins the lock with a member lock of its own
(:func:`strider_jax.sweep.lock.join_run`), so a second run is refused while any process of
this one still writes. Then the list is broadcast to every process (:func:`broadcast`,
which also orders the start: nobody writes before process 0 has cleaned up, and process 0
cannot release the folder before the others hold it), and process ``i`` of ``P`` computes
the missing chunks ``i, i + P, i + 2P, ...`` on its own local devices. No process waits for
another after that; whichever finds every chunk done writes the final manifest. Chunk files
are atomic, so a resume with any number of processes recomputes exactly the missing ones.

Launching::

    # SLURM: one task per host (or per GPU), all on the same --out
    srun --ntasks=4 strider sweep sweeps/gpu_100m.toml --out /shared/gpu_100m --distributed

    # by hand, host A (process 0) and host B (process 1)
    strider sweep SPEC --out /shared/DIR --distributed \\
        --coordinator hostA:12345 --num-processes 2 --process-id 0
    strider sweep SPEC --out /shared/DIR --distributed \\
        --coordinator hostA:12345 --num-processes 2 --process-id 1
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

__all__ = ["ProcessInfo", "initialize", "process_info", "broadcast", "share"]

T = TypeVar("T")


@dataclass(frozen=True)
class ProcessInfo:
    """This process's place among the processes of a run.

    Attributes:
        index: process id in ``[0, count)``.
        count: number of processes.
    """

    index: int
    count: int

    @property
    def label(self) -> str:
        """``"p1/4"``, or ``""`` for a single process."""
        return "" if self.count == 1 else f"p{self.index}/{self.count}"


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, timeout_s: int = 300) -> ProcessInfo:
    """Join a multi-process run (``jax.distributed.initialize``); call before any JAX work.

    Args:
        coordinator: ``host:port`` of process 0; None to auto-detect (SLURM, Open MPI).
        num_processes: number of processes (with ``coordinator``).
        process_id: this process's id in ``[0, num_processes)`` (with ``coordinator``).
        timeout_s: how long to wait for every process to join [s].

    Raises:
        ValueError: an incomplete or inconsistent explicit setting, or no cluster found.
    """
    import jax

    explicit = (coordinator, num_processes, process_id)
    if any(v is not None for v in explicit) and any(v is None for v in explicit):
        raise ValueError("--coordinator, --num-processes and --process-id go together: give "
                         "all three, or none to auto-detect SLURM / Open MPI")
    if num_processes is not None:
        if num_processes < 1:
            raise ValueError(f"--num-processes = {num_processes} is invalid; allowed: >= 1")
        if not 0 <= process_id < num_processes:
            raise ValueError(f"--process-id = {process_id} is invalid; allowed: "
                             f"[0, {num_processes - 1}]")
    try:
        jax.distributed.initialize(coordinator_address=coordinator,
                                   num_processes=num_processes, process_id=process_id,
                                   initialization_timeout=timeout_s)
    except (ValueError, RuntimeError) as err:
        raise ValueError(f"--distributed: could not join the run ({err}); outside SLURM or "
                         "Open MPI give --coordinator HOST:PORT --num-processes N "
                         "--process-id I") from None
    return process_info()


def process_info() -> ProcessInfo:
    """The current process's :class:`ProcessInfo` (one process unless initialised)."""
    import jax

    return ProcessInfo(index=jax.process_index(), count=jax.process_count())


def broadcast(values: np.ndarray, info: ProcessInfo) -> np.ndarray:
    """Process 0's ``values`` on every process (every process must call it, same shape).

    Args:
        values: int64 array; only process 0's contents matter.
        info: the run's processes.
    """
    if info.count == 1:
        return np.asarray(values)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.broadcast_one_to_all(np.asarray(values, np.int64)))


def share(items: Sequence[T], info: ProcessInfo) -> list[T]:
    """This process's share of ``items``: every ``count``-th from ``index``."""
    return list(items[info.index::info.count])


def describe(info: ProcessInfo, devices: Sequence[Any]) -> dict[str, Any]:
    """JSON record of this process and its devices."""
    return {"process_index": info.index, "process_count": info.count,
            "devices": [str(d) for d in devices],
            "device_kind": devices[0].device_kind if devices else None,
            "platform": devices[0].platform if devices else None}
