"""Design sweeps: spec files, a chunked sharded engine, resumable Parquet results.

Run a spec with :func:`run_sweep` (CLI ``strider sweep``), read the results with
:func:`load`, or push any set of designs through the same kernel with :func:`evaluate`.
"""

from strider_jax.sweep.axes import DesignSpace as DesignSpace
from strider_jax.sweep.engine import Kernel as Kernel
from strider_jax.sweep.engine import auto_chunk as auto_chunk
from strider_jax.sweep.engine import evaluate as evaluate
from strider_jax.sweep.engine import evaluate_iter as evaluate_iter
from strider_jax.sweep.engine import invalid_mask as invalid_mask
from strider_jax.sweep.engine import run_sweep as run_sweep
from strider_jax.sweep.results import TRAJECTORY_COLUMNS as TRAJECTORY_COLUMNS
from strider_jax.sweep.results import failure_counts as failure_counts
from strider_jax.sweep.results import load as load
from strider_jax.sweep.results import load_manifest as load_manifest
from strider_jax.sweep.results import load_trajectories as load_trajectories
from strider_jax.sweep.results import top_designs as top_designs
from strider_jax.sweep.spec import SpecError as SpecError
from strider_jax.sweep.spec import SweepSpec as SweepSpec
from strider_jax.sweep.spec import load_spec as load_spec
from strider_jax.sweep.spec import parse_spec as parse_spec
from strider_jax.sweep.summary import SweepSummary as SweepSummary

__all__ = [
    "DesignSpace",
    "Kernel",
    "SpecError",
    "SweepSpec",
    "SweepSummary",
    "TRAJECTORY_COLUMNS",
    "auto_chunk",
    "evaluate",
    "evaluate_iter",
    "failure_counts",
    "invalid_mask",
    "load",
    "load_manifest",
    "load_spec",
    "load_trajectories",
    "parse_spec",
    "run_sweep",
    "top_designs",
]
