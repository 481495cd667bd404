"""The swing foot's ground contact over one step (``contact="liftoff"``).

Reads the saved :class:`~strider_jax.Trajectory` of one design (``Config(save_trajectory=
True)``) and draws, against time, the normal and tangential ground force with the friction
cone ``+-mu F_n``, the stick and slide intervals, the lift-off time, and the foot's height
and horizontal travel. Host-only (NumPy, matplotlib): the foot position is
``F = sum_i l_i (sin q_i, -cos q_i)`` from the saved angles.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import numpy as np
from matplotlib.figure import Figure

from strider_jax.contact import Phase
from strider_jax.design import Design
from strider_jax.failure import Failure
from strider_jax.simulate import Solution

__all__ = ["contact_force_figure"]

_PHASE_STYLE = {
    Phase.STICK: ("tab:green", "stick"),
    Phase.SLIDE_FORWARD: ("tab:orange", "slide +x"),
    Phase.SLIDE_BACKWARD: ("tab:red", "slide -x"),
}


def _spans(t: np.ndarray, phase: np.ndarray, code: int) -> list[tuple[float, float]]:
    """Time intervals ``[t_a, t_b]`` over which the sample phase equals ``code``.

    The phase of sample ``k`` is the phase from ``t_k`` to ``t_{k+1}``.
    """
    inside = phase[:-1] == code
    edges = np.flatnonzero(np.diff(np.concatenate([[False], inside, [False]]).astype(int)))
    return [(float(t[a]), float(t[b])) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def contact_force_figure(design: Design, solution: Solution) -> Figure:
    """Ground force on the swing foot and the foot's motion against time.

    Args:
        design: the single design that was simulated (no batch axis).
        solution: its :class:`~strider_jax.Solution`, simulated with
            ``save_trajectory=True`` (in ``contact="liftoff"``; in the other modes the foot
            is never modelled in contact and the force panel says so).

    Returns:
        A two-panel :class:`~matplotlib.figure.Figure`: forces [N] with the friction cone
        and phase shading, and the foot height and horizontal travel [m].

    Raises:
        ValueError: no saved trajectory, or a batched design.
    """
    traj = solution.trajectory
    if traj is None or traj.contact_force is None:
        raise ValueError("contact_force_figure needs a solution simulated with "
                         "Config(save_trajectory=True)")
    if np.ndim(traj.t) != 1:
        raise ValueError("contact_force_figure draws one design; index the batch first")
    valid = np.asarray(traj.valid)
    t = np.asarray(traj.t)[valid]
    q = np.asarray(traj.q)[valid]
    force = np.asarray(traj.contact_force)[valid]
    phase = np.asarray(traj.contact_phase)[valid]
    lengths = np.asarray(design.length, dtype=float)
    foot = np.stack([np.sin(q) @ lengths, -np.cos(q) @ lengths], axis=-1)
    mu = float(np.asarray(design.mu))
    result = solution.result
    failure = Failure(int(np.asarray(result.failure)))
    t_lift = float(np.asarray(result.liftoff_time))

    fig = Figure(figsize=(8.0, 6.0), constrained_layout=True)
    ax_f, ax_x = fig.subplots(2, 1, sharex=True)
    in_contact = phase != int(Phase.FREE)
    for code, (color, label) in _PHASE_STYLE.items():
        for k, (a, b) in enumerate(_spans(t, phase, int(code))):
            ax_f.axvspan(a, b, color=color, alpha=0.12, lw=0, label=label if k == 0 else None)
    ax_f.plot(t, force[:, 1], color="k", lw=1.5, label="normal $F_n$")
    ax_f.plot(t, force[:, 0], color="tab:blue", lw=1.2, label="tangential $F_t$")
    if np.any(in_contact):
        cone = np.where(in_contact, mu * force[:, 1], np.nan)
        ax_f.plot(t, cone, "--", color="0.5", lw=0.8, label=rf"$\pm\mu F_n$ ($\mu$ = {mu:g})")
        ax_f.plot(t, -cone, "--", color="0.5", lw=0.8)
        if 0.0 < t_lift < t[-1] and phase[-1] == int(Phase.FREE):
            for ax in (ax_f, ax_x):
                ax.axvline(t_lift, color="tab:purple", lw=1.0, ls=":")
            ax_f.annotate(f"lift-off {t_lift:.3f} s", (t_lift, 0.0), xytext=(4, 8),
                          textcoords="offset points", color="tab:purple", fontsize=8)
    else:
        ax_f.text(0.5, 0.5, "the swing foot is not modelled in ground contact\n"
                  "(simulate with contact=liftoff)", transform=ax_f.transAxes,
                  ha="center", va="center", color="0.4")
    ax_f.axhline(0.0, color="0.7", lw=0.6)
    ax_f.set_ylabel("ground force on the foot [N]")
    ax_f.legend(loc="best", fontsize=8, ncols=2)
    slid = float(np.asarray(result.slide_distance))
    ax_f.set_title(f"{failure.label}: lift-off {t_lift:.4f} s, slide {slid:.4f} m",
                   fontsize=10)

    ax_x.plot(t, foot[:, 1], color="k", lw=1.2, label="height $y_F$")
    ax_x.plot(t, foot[:, 0] - foot[0, 0], color="tab:blue", lw=1.2,
              label=r"travel $x_F - x_F(0)$")
    ax_x.axhline(0.0, color="0.7", lw=0.6)
    ax_x.set_xlabel("time [s]")
    ax_x.set_ylabel("swing foot [m]")
    ax_x.legend(loc="best", fontsize=8)
    return fig
