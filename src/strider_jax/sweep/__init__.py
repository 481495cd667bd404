"""Design sweeps: spec files, a chunked sharded kernel, resumable Parquet results.

Run a spec with :func:`run_sweep` (CLI ``strider sweep``), read the results with
:func:`load`, or push any set of designs through the same kernel with :func:`evaluate`.

Modules, one idea each: :mod:`~strider_jax.sweep.spec` (spec files, no JAX),
:mod:`~strider_jax.sweep.axes` (design spaces), :mod:`~strider_jax.sweep.kernel` (the
jitted sharded kernel), :mod:`~strider_jax.sweep.pipeline` (dispatch, collect, chunk
tables), :mod:`~strider_jax.sweep.folder` (the results folder's lifecycle),
:mod:`~strider_jax.sweep.estimate` (a plan's size and expected time),
:mod:`~strider_jax.sweep.run` (:func:`run_sweep`), :mod:`~strider_jax.sweep.evaluate`
(:func:`evaluate`), :mod:`~strider_jax.sweep.store` (atomic, verified chunk files),
:mod:`~strider_jax.sweep.results` (readers and queries, no JAX),
:mod:`~strider_jax.sweep.lock`,
:mod:`~strider_jax.sweep.distributed`, :mod:`~strider_jax.sweep.summary`.

The namespace is lazy (PEP 562): reading results (:func:`load`, ``strider info``,
``strider top``) loads neither JAX nor the kernel.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from strider_jax import lazy_namespace

_EXPORTS: dict[str, str] = {
    "DesignSpace": "strider_jax.sweep.axes",
    "Kernel": "strider_jax.sweep.kernel",
    "SpecError": "strider_jax.sweep.spec",
    "SweepSpec": "strider_jax.sweep.spec",
    "SweepSummary": "strider_jax.sweep.summary",
    "TRAJECTORY_COLUMNS": "strider_jax.sweep.store",
    "auto_chunk": "strider_jax.sweep.kernel",
    "completeness": "strider_jax.sweep.results",
    "evaluate": "strider_jax.sweep.evaluate",
    "evaluate_iter": "strider_jax.sweep.evaluate",
    "failure_counts": "strider_jax.sweep.results",
    "invalid_mask": "strider_jax.sweep.kernel",
    "load": "strider_jax.sweep.results",
    "load_manifest": "strider_jax.sweep.store",
    "load_spec": "strider_jax.sweep.spec",
    "load_trajectories": "strider_jax.sweep.results",
    "parse_spec": "strider_jax.sweep.spec",
    "partial_note": "strider_jax.sweep.results",
    "run_sweep": "strider_jax.sweep.run",
    "top_designs": "strider_jax.sweep.results",
}
"""Public name -> the module that defines it."""

__all__ = [
    "DesignSpace",
    "Kernel",
    "SpecError",
    "SweepSpec",
    "SweepSummary",
    "TRAJECTORY_COLUMNS",
    "auto_chunk",
    "completeness",
    "evaluate",
    "evaluate_iter",
    "failure_counts",
    "invalid_mask",
    "load",
    "load_manifest",
    "load_spec",
    "load_trajectories",
    "parse_spec",
    "partial_note",
    "run_sweep",
    "top_designs",
]


__getattr__, __dir__ = lazy_namespace(__name__, _EXPORTS)


if TYPE_CHECKING:
    from strider_jax.sweep.axes import DesignSpace
    from strider_jax.sweep.evaluate import evaluate, evaluate_iter
    from strider_jax.sweep.kernel import Kernel, auto_chunk, invalid_mask
    from strider_jax.sweep.results import (
        completeness,
        failure_counts,
        load,
        load_trajectories,
        partial_note,
        top_designs,
    )
    from strider_jax.sweep.run import run_sweep
    from strider_jax.sweep.spec import SpecError, SweepSpec, load_spec, parse_spec
    from strider_jax.sweep.store import TRAJECTORY_COLUMNS, load_manifest
    from strider_jax.sweep.summary import SweepSummary
