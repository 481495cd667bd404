"""Physics invariants of the JAX model: energy, convergence order, precision, EOM."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from strider_jax import Config, Failure, make_design, simulate
from strider_jax.physics.model import (
    accelerations,
    chain_constants,
    joint_positions,
    kinetic_energy,
    mass_matrix,
    potential_energy,
    solve_spd4,
)

# Passive runs never arm touchdown (arm_height far above the robot), so they last t_max.
NEVER_ARM = 100.0
ENERGY_CONFIG = Config(contact="lenient", t_max=1.0, save_trajectory=True)


def _energy_drift(design, spring: float = 0.0) -> float:
    sol = simulate(design, ENERGY_CONFIG)
    assert Failure(int(sol.result.failure)) is Failure.NO_TOUCHDOWN
    tr = sol.trajectory
    consts = chain_constants(design)

    def energy(q, qd):
        flex = q[2] - q[1]
        return kinetic_energy(consts, q, qd) + potential_energy(consts, q) + 0.5 * spring * flex**2

    e = np.asarray(jax.vmap(energy)(tr.q, tr.qd))[np.asarray(tr.valid)]
    assert np.asarray(tr.t)[np.asarray(tr.valid)][-1] == pytest.approx(1.0)
    return float(np.max(np.abs(e - e[0])) / abs(e[0]))


def test_energy_conserved_without_control():
    """k = 0, PD off: total energy drift <= 1e-8 relative over 1 s (fp64, dt = 1 ms)."""
    assert _energy_drift(make_design(k=0.0, kp=0.0, kd=0.0, arm_height=NEVER_ARM)) <= 1e-8


def test_energy_with_pd_spring_conserved():
    """PD spring alone (Kd = 0): energy including the spring is conserved likewise."""
    design = make_design(k=0.0, kp=200.0, kd=0.0, arm_height=NEVER_ARM)
    assert _energy_drift(design, spring=200.0) <= 1e-8


def test_rk4_convergence_order():
    """Halving dt: the error of the state at t = 0.4 s falls 2^p-fold with p in [3.7, 4.3].

    The error at dt is estimated by the difference to dt/2 (Richardson); dt >= 2 ms is
    pre-asymptotic here because the flexure PD is stiff (kp = 200 N m/rad on a light thigh).
    """
    design = make_design(arm_height=NEVER_ARM)

    def end_state(dt: float) -> np.ndarray:
        r = simulate(design, Config(contact="lenient", dt=dt, t_max=0.4)).result
        return np.array([r.end_lean_deg, r.end_spacing, r.cg_height_change])

    a, b, c = (end_state(dt) for dt in (1e-3, 5e-4, 2.5e-4))
    order = np.log2(np.linalg.norm(a - b) / np.linalg.norm(b - c))
    assert 3.7 <= order <= 4.3, order


def test_fp32_matches_fp64_at_nominal():
    r64 = simulate(make_design(), Config(contact="lenient")).result
    r32 = simulate(make_design(dtype=jnp.float32),
                   Config(contact="lenient", precision="f32")).result
    assert int(r32.failure) == int(r64.failure) == Failure.OK
    for name, v64 in r64.to_dict().items():
        v32 = float(getattr(r32, name))
        assert abs(v32 - float(v64)) <= 1e-3 * abs(float(v64)) + 1e-6, name


def _link_lagrangian(design, q, qd):
    """``T - V`` of the chain from each link's CG position and velocity (``e_i = (sin q_i,
    -cos q_i)``, absolute angles, the joints summed from the pin): nothing of the closed
    form's lever constants (``A``, ``B``), as the reference's energy test does."""
    def cgs(q):
        e = jnp.stack([jnp.sin(q), -jnp.cos(q)], axis=-1)
        joints = jnp.cumsum(design.length[:, None] * e, axis=0) - design.length[:, None] * e
        return joints + design.cg[:, None] * e

    x, v = jax.jvp(cgs, (q,), (qd,))
    kinetic = 0.5 * jnp.sum(design.mass * jnp.sum(v**2, axis=-1))
    kinetic += 0.5 * jnp.sum(design.link_inertias() * qd**2)
    return kinetic - jnp.sum(design.mass * design.gravity * x[:, 1])


def test_closed_form_eom_matches_autodiff_lagrangian():
    """M, h, G from the closed form equal those of jax autodiff on T - V at random states,
    with ``T - V`` from the links' CG kinematics (a wrong lever arm in the closed form's
    ``A`` halved the step time and passed when ``T`` came from ``mass_matrix``); the
    model's ``kinetic_energy`` and ``potential_energy`` give the same ``T - V``."""
    design = make_design(l3=0.8, c4=0.3, inertia_scale=2.0)
    consts = chain_constants(design)
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = jnp.asarray(rng.uniform(-3, 3, 4))
        qd = jnp.asarray(rng.uniform(-2, 2, 4))
        lag = lambda q, qd: _link_lagrangian(design, q, qd)  # noqa: E731
        np.testing.assert_allclose(
            kinetic_energy(consts, q, qd) - potential_energy(consts, q), lag(q, qd),
            rtol=1e-12, atol=1e-12)
        M = jax.hessian(lag, argnums=1)(q, qd)
        np.testing.assert_allclose(M, mass_matrix(consts, q), rtol=1e-12, atol=1e-12)
        # Euler-Lagrange: M qdd + (d/dq dL/dqd) qd - dL/dq = Q
        cross = jax.jacfwd(jax.grad(lag, argnums=1), argnums=0)(q, qd)
        Q = jnp.asarray(rng.uniform(-1, 1, 4))
        expected = jnp.linalg.solve(M, Q - cross @ qd + jax.grad(lag, argnums=0)(q, qd))
        np.testing.assert_allclose(accelerations(consts, q, qd, Q), expected, rtol=1e-10)


def test_solve_spd4_matches_numpy():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    M = a @ a.T + 4 * np.eye(4)
    b = rng.normal(size=4)
    np.testing.assert_allclose(solve_spd4(jnp.asarray(M), jnp.asarray(b)),
                               np.linalg.solve(M, b), rtol=1e-12)


def test_start_pose_has_foot_on_ground_and_cg_ahead():
    from strider_jax.physics.model import com_position
    from strider_jax.physics.start import start_pose

    design = make_design(l3=0.9, c4=0.2, cg_offset=0.02, shank_angle0_deg=-3.0)
    pose = start_pose(design)
    assert bool(pose.feasible)
    points = joint_positions(design, pose.q)
    assert abs(float(points[4, 1])) < 1e-12  # foot on the ground
    assert float(points[4, 0]) < 0.0  # behind O
    assert float(com_position(design, pose.q)[0]) == pytest.approx(0.02, abs=1e-12)
    assert float(pose.q[1]) == float(pose.q[2])  # pelvis and thigh collinear
    assert float(jnp.rad2deg(pose.q[3])) == pytest.approx(-3.0)
