"""Saved trajectories as host tables: joint, foot and CG positions from the model's kinematics.

The plots take these (NumPy arrays and pandas tables) and never compute with JAX:

- :func:`step_frames`: one design's step as a :class:`StepFrames` (the chain O (stance
  pin) -> H (hip) -> P (pelvis end) -> K (knee) -> F (swing foot) at every saved RK4
  sample, from :func:`strider_jax.physics.model.joint_positions`, the CG from
  :func:`strider_jax.physics.model.com_position`, the contact force and phase where saved);
- :func:`trajectory_frame`: a batch's trajectories in the sweep's long format;
- :func:`simulate_rows`, :func:`simulate_frames`: simulate table rows or one design again
  with trajectories and return those.

Computed in the trajectory's own dtype; nothing here enables 64-bit mode. Importing this
module loads no JAX: the functions that run the model import it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from strider_jax.core.config import Config
from strider_jax.core.failure import Failure
from strider_jax.core.names import design_ids
from strider_jax.core.params import PARAM_NAMES

if TYPE_CHECKING:
    from strider_jax.core.design import Design
    from strider_jax.core.types import Solution

__all__ = ["JOINTS", "PHASE_LABELS", "StepFrames", "step_frames", "trajectory_frame",
           "simulate_rows", "simulate_frames", "row_design"]

JOINTS: tuple[str, ...] = ("O", "H", "P", "K", "F")
"""The chain's points in order: stance pin, hip, pelvis end, knee, swing foot."""

PHASE_LABELS: tuple[str, ...] = ("free", "stick", "slide_forward", "slide_backward")
"""Labels of the contact phases by code (:class:`strider_jax.physics.contact.Phase`)."""


@dataclass(frozen=True)
class StepFrames:
    """The valid samples of one saved step, in host NumPy arrays.

    Attributes:
        t: sample times up to and including the step's end, (N,) [s].
        q: absolute link angles, (N, 4) [rad].
        points: joints O, H, P, K, F at each sample, (N, 5, 2) [m].
        com: whole-robot centre of gravity at each sample, (N, 2) [m].
        failure: the step's :class:`Failure`.
        stride: the step's stride [m].
        max_clearance: highest swing-foot height [m].
        clearance_peak_time: time of that peak [s].
        initial_penetration: the foot's deepest dip below ground before arming [m].
        force: ground force on the swing foot ``(F_t, F_n)``, (N, 2) [N], or None where
            the trajectory holds none.
        phase: contact phase label of each sample (:data:`PHASE_LABELS`), (N,), or None.
        mu: the design's friction coefficient [-].
        liftoff_time: lift-off time [s] (0 outside liftoff mode).
        slide_distance: slide before lift-off [m].
        valid: whether the step is valid (every margin > 0), or None if not known.
    """

    t: np.ndarray
    q: np.ndarray
    points: np.ndarray
    com: np.ndarray
    failure: Failure
    stride: float
    max_clearance: float
    clearance_peak_time: float
    initial_penetration: float
    force: np.ndarray | None = None
    phase: np.ndarray | None = None
    mu: float = float("nan")
    liftoff_time: float = 0.0
    slide_distance: float = 0.0
    valid: bool | None = None

    @property
    def foot_height(self) -> np.ndarray:
        """Swing-foot height ``y_F``, (N,) [m]."""
        return self.points[:, 4, 1]

    @property
    def link_angles_deg(self) -> np.ndarray:
        """Link angles from the vertical: stance lean ``180 - q1``, then ``q2..q4``, (N, 4)
        [deg]."""
        deg = np.rad2deg(self.q)
        return np.column_stack([180.0 - deg[:, 0], deg[:, 1:]])

    def strobe_indices(self, interval: float) -> np.ndarray:
        """Sample indices nearest to ``0, interval, 2 interval, ...`` plus the last sample.

        Raises:
            ValueError: ``interval <= 0``.
        """
        if not interval > 0.0:
            raise ValueError(f"interval = {interval!r} is invalid; allowed range (0, inf) s")
        targets = np.arange(0.0, self.t[-1], interval)
        idx = np.clip(np.searchsorted(self.t, targets - 1e-9), 0, len(self.t) - 1)
        return np.unique(np.append(idx, len(self.t) - 1))


def step_frames(design: Design, solution: Solution) -> StepFrames:
    """The valid samples of one step and the joint positions along them.

    Args:
        design: the single (unbatched) design that was simulated.
        solution: its :class:`~strider_jax.Solution`, simulated with ``save_trajectory``.

    Raises:
        ValueError: no saved trajectory, or a batched design/solution.
    """
    import jax

    from strider_jax.physics.model import com_position, joint_positions

    traj = solution.trajectory
    if traj is None:
        raise ValueError(
            "solution has no trajectory: simulate with Config(save_trajectory=True) "
            "to draw the step"
        )
    if design.batch_shape or np.ndim(traj.t) != 1:
        shape = design.batch_shape or np.shape(traj.t)[:-1]
        raise ValueError(
            f"step plots take one design; got batch shape {shape} "
            "(index the design and solution first)"
        )
    valid = np.asarray(traj.valid)
    n = max(int(valid.sum()), 1)
    q = np.asarray(traj.q)[:n]
    design = design.astype(q.dtype)
    points = np.asarray(jax.vmap(joint_positions, in_axes=(None, 0))(design, q))
    com = np.asarray(jax.vmap(com_position, in_axes=(None, 0))(design, q))
    r = solution.result
    force = None if traj.contact_force is None else np.asarray(traj.contact_force)[:n]
    phase = (None if traj.contact_phase is None
             else np.asarray(PHASE_LABELS)[np.asarray(traj.contact_phase)[:n]])
    return StepFrames(
        t=np.asarray(traj.t)[:n], q=q, points=points, com=com,
        failure=Failure(int(r.failure)), stride=float(r.stride),
        max_clearance=float(r.max_clearance), clearance_peak_time=float(r.clearance_peak_time),
        initial_penetration=float(r.initial_penetration), force=force, phase=phase,
        mu=float(np.asarray(design.mu)), liftoff_time=float(r.liftoff_time),
        slide_distance=float(r.slide_distance),
        valid=bool(r.valid))


def trajectory_frame(design: Design, solution: Solution,
                     design_id: Any | None = None) -> pd.DataFrame:
    """Long-format trajectories of a batch, valid samples only (the sweep's layout).

    Args:
        design: batched design, fields (B, ...).
        solution: its solution with a saved trajectory, (B, N) samples.
        design_id: ids (B,), default ``arange(B)``.

    Returns:
        Columns ``design_id, t [s], q1..q4 [rad], qd1..qd4 [rad/s], foot_x, foot_y [m]``,
        with the foot from :func:`strider_jax.physics.model.joint_positions`.

    Raises:
        ValueError: no saved trajectory, or an unbatched design.
    """
    import jax

    from strider_jax.physics.model import joint_positions

    traj = solution.trajectory
    if traj is None:
        raise ValueError("solution has no trajectory: simulate with "
                         "Config(save_trajectory=True)")
    if len(design.batch_shape) != 1:
        raise ValueError(f"trajectory_frame takes a batch (B,); got {design.batch_shape}")
    t, q, qd = np.asarray(traj.t), np.asarray(traj.q), np.asarray(traj.qd)
    valid = np.asarray(traj.valid)
    n = q.shape[0]
    ids = design_ids(design_id, n)
    design = design.astype(q.dtype)
    per_sample = jax.vmap(joint_positions, in_axes=(None, 0))
    foot = np.asarray(jax.vmap(per_sample)(design, q))[..., 4, :]
    data = {"design_id": np.broadcast_to(ids[:, None], valid.shape)[valid].astype(np.int64),
            "t": t[valid]}
    for i in range(4):
        data[f"q{i + 1}"] = q[..., i][valid]
    for i in range(4):
        data[f"qd{i + 1}"] = qd[..., i][valid]
    data["foot_x"] = foot[..., 0][valid]
    data["foot_y"] = foot[..., 1][valid]
    return pd.DataFrame(data)


def _padded_design(rows: pd.DataFrame, config: Config) -> tuple[Design, int]:
    """The rows' designs, padded (repeating the last) to the next power of two."""
    from strider_jax.core.design import design_from_rows

    n = len(rows)
    size = 1 << max(n - 1, 0).bit_length()
    cols = {name: rows[name].to_numpy(float) for name in PARAM_NAMES if name in rows}
    cols = {k: np.concatenate([v, np.repeat(v[-1:], size - n)]) for k, v in cols.items()}
    return design_from_rows(cols, dtype=config.dtype), n


def simulate_rows(rows: pd.DataFrame, config: Config) -> pd.DataFrame:
    """Simulate table rows again with trajectories, in the sweep's long format.

    The batch is padded (repeating the last row) to the next power of two, so a few
    batch shapes cover every call and the compiled function is reused.
    """
    import jax

    from strider_jax.physics.simulate import simulate

    design, n = _padded_design(rows, config)
    sol = simulate(design, config.replace(save_trajectory=True))
    head = jax.tree.map(lambda x: x[:n], (design, sol))
    return trajectory_frame(*head, design_id=np.asarray(rows["design_id"]))


def simulate_frames(design: Design, config: Config | None = None) -> StepFrames:
    """Simulate one design with its trajectory and return its :class:`StepFrames`."""
    from strider_jax.physics.simulate import simulate

    config = (config or Config()).replace(save_trajectory=True)
    return step_frames(design.astype(config.dtype), simulate(design, config))


def row_design(row: Any, dtype: Any = None) -> Design:
    """The single design of one table row (a pandas Series of parameter columns)."""
    import jax

    from strider_jax.core.design import design_from_rows

    cols = {name: np.asarray([float(row[name])]) for name in PARAM_NAMES if name in row}
    return jax.tree.map(lambda x: x[0], design_from_rows(cols, dtype=dtype))

