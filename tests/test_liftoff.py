"""Liftoff contact (``contact="liftoff"``): the swing foot in unilateral Coulomb contact.

One batch of designs is simulated once with saved trajectories (one compile) and checked
for: no penetration, a non-negative normal force until lift-off, the energy balance
``E(t) - E(0) = W_act(t) + W_contact(t)``, fp64 agreement with the independent reference
(failure code equal, metrics within 1e-4 relative or 1e-6 absolute, as
``tests/test_agreement.py``) and batch-order independence (vmap). The reference runs in a
thread while JAX compiles.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from finite_differences import assert_grad_matches_central_differences
from strider_jax import (
    METRIC_NAMES,
    Config,
    Failure,
    design_from_columns,
    make_design,
    simulate,
    simulate_step,
)
from strider_jax.core.design import design_to_columns
from strider_jax.physics.contact import Phase
from strider_jax.physics.model import (
    chain_constants,
    foot_position,
    foot_velocity,
    kinetic_energy,
    potential_energy,
)
from strider_jax.reference import simulate_reference

REL, ABS = 1e-4, 1e-6
CONFIG = Config(contact="liftoff", save_trajectory=True)
N_RANDOM = 6
BOX = {"l3": (0.5, 1.5), "l4": (1.2, 1.5), "c4": (0.05, 0.75), "k": (1.0, 10.0),
       "mu": (0.0, 0.6)}
# Table 2 (held 1.08 s, then lifts), on a frictionless floor (slides, lifts), at mu = 0.3
# (sticks, slips, lifts), with the CG 10 cm behind the stance pin (held until t_max), and
# two paper-grid designs that fall dragging their foot towards Painleve's singularity: one
# falls (hip to the ground) with the normal force at ~7.8 kN, one jams (1.553 s)
FIXED = {"l3": [0.5] * 4 + [0.9, 0.9], "l4": [1.3] * 4 + [1.2, 1.1],
         "c4": [0.42] * 4 + [0.0, 0.0], "k": [5.0] * 4 + [1.0, 5.0],
         "mu": [0.8, 0.0, 0.3, 0.8, 0.8, 0.8], "cg_offset": [0.01, 0.01, 0.01, -0.1, 0.01, 0.01]}
N_FIXED = len(FIXED["l3"])
N = N_FIXED + N_RANDOM


def _columns() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    cols = {name: np.concatenate([FIXED[name], rng.uniform(lo, hi, N_RANDOM)])
            for name, (lo, hi) in BOX.items()}
    cols["cg_offset"] = np.concatenate([FIXED["cg_offset"], np.full(N_RANDOM, 0.01)])
    return cols


def _references(params: dict[str, np.ndarray]) -> list:
    out = []
    for i in range(N):
        p = {name: float(params[name][i]) for name in params if not name.startswith("I")}
        out.append(simulate_reference({**p, "contact": "liftoff"}))
    return out


@jax.jit
def _heights_and_energies(design, q, qd):
    """Foot positions (B, N, 2) and ``(T, T + V)`` (B, N, 2) at every sample."""
    def one(d, q, qd):
        consts = chain_constants(d)
        heights = jax.vmap(lambda qi: foot_position(d, qi))(q)
        kinetic = jax.vmap(lambda qi, wi: kinetic_energy(consts, qi, wi))(q, qd)
        return heights, jnp.stack([kinetic, kinetic + jax.vmap(
            lambda qi: potential_energy(consts, qi))(q)], axis=-1)

    return jax.vmap(one)(design, q, qd)


@pytest.fixture(scope="module")
def runs():
    design = design_from_columns(_columns(), N)
    with ThreadPoolExecutor(1) as pool:
        refs = pool.submit(_references, design_to_columns(design))
        solution = simulate(design, CONFIG)
        tr = solution.trajectory
        feet, energy = _heights_and_energies(design, tr.q, tr.qd)
        jax.block_until_ready((solution, feet, energy))
        return design, solution, refs.result(), np.asarray(feet), np.asarray(energy)


def _row(tree, i):
    return jax.tree.map(lambda x: x[i], tree)


def _valid(solution, i):
    tr = solution.trajectory
    v = np.asarray(tr.valid[i])
    return {name: np.asarray(getattr(tr, name)[i])[v]
            for name in ("t", "q", "qd", "contact_force", "contact_phase", "work")}


def test_failure_codes_match_reference(runs):
    _, solution, refs, _, _ = runs
    labels = [Failure(int(f)).label for f in solution.result.failure]
    assert labels == [r.failure for r in refs]
    assert labels[:N_FIXED] == ["ok", "ok", "ok", "no_liftoff", "fell", "no_liftoff"]
    assert labels.count("ok") >= 5


def test_jam_agrees_with_reference(runs):
    """Held until t_max (design 3), falling while sliding near Painleve's singularity
    (design 4) and jammed mid-slide (design 5): the reference's runs end at the same times
    after the same slides (the JAX step shrinks near the singularity, so the jam is located
    to ~1e-5 s, not to a step of dt)."""
    _, solution, refs, _, _ = runs
    result = solution.result
    assert float(result.liftoff_time[3]) == pytest.approx(CONFIG.t_max, abs=1e-9)
    for i in (4, 5):
        t_end = float(result.step_time[i] if i == 4 else result.liftoff_time[i])
        assert 1.0 < t_end < CONFIG.t_max - 0.5, i
        # a jam is located to ~1e-5 s; a fall is seen at the end of a (shortened) step
        tol = 0.2 * CONFIG.dt if i == 4 else 2e-2 * CONFIG.dt
        assert float(refs[i].t[-1]) == pytest.approx(t_end, abs=tol), i
        slid = float(result.slide_distance[i])
        assert slid > 0.5, i
        assert refs[i].metrics["slide_distance"] == pytest.approx(slid, rel=1e-4), i


def test_metrics_agree_with_reference(runs):
    _, solution, refs, _, _ = runs
    result = solution.result
    checked = 0
    for i, ref in enumerate(refs):
        if ref.failure != "ok":
            continue
        checked += 1
        for name in METRIC_NAMES:
            a, b = float(getattr(result, name)[i]), ref.metrics[name]
            assert math.isfinite(b), name
            err = abs(a - b)
            assert err <= REL * abs(b) or err <= ABS, (i, name, a, b)
    assert checked >= 5


def test_table2_steps_only_after_tipping_over_its_planted_foot(runs):
    """The paper's design with its foot held by the ground (mu = 0.8): the foot sticks while
    the robot tips forward, lifts at 1.075 s, and touches down with the stance past 50 deg
    (the paper-compatible step: 0.618 s, ending upright)."""
    _, solution, refs, _, _ = runs
    r = _row(solution.result, 0)
    assert Failure(int(r.failure)) is Failure.OK
    assert float(r.liftoff_time) == pytest.approx(1.075455, abs=2e-6)
    assert float(r.liftoff_time) == pytest.approx(refs[0].metrics["liftoff_time"], rel=1e-5)
    assert float(r.slide_distance) == 0.0  # it lifts at the moment it would start to slip
    assert float(r.step_time) > 1.5 and float(r.end_lean_deg) > 50.0
    held = _row(solution.result, 3)  # CG behind the pin: held to t_max
    assert Failure(int(held.failure)) is Failure.NO_LIFTOFF
    assert float(held.liftoff_time) == pytest.approx(CONFIG.t_max)


def test_painleve_slide_and_lift_off_at_the_slip_point(runs):
    """Where Table 2's foot can no longer stick, sliding backward has a non-positive
    denominator D_nn + mu D_nt (Painleve), while the free foot accelerates upward (r_n < 0):
    a foot that cannot stick there lifts."""
    from strider_jax.physics.contact import contact_dynamics
    from strider_jax.physics.control import generalized_forces, joint_torques

    design, _, refs, _, _ = runs
    d = _row(design, 0)
    ref = refs[0]
    k = int(np.searchsorted(ref.t, ref.metrics["liftoff_time"])) - 1  # just before the slip
    q, qd = jnp.asarray(ref.q[k]), jnp.asarray(ref.qd[k])
    consts = chain_constants(d)
    Q = generalized_forces(joint_torques(d, q, qd))
    anchor = foot_position(d, q)[0]

    def solve(phase, **flags):
        return contact_dynamics(d, consts, q, qd, Q, jnp.asarray(int(phase)), anchor, 20.0,
                                **flags)

    stick = solve(Phase.STICK)
    assert stick.consistent and stick.force[1] > 0.0
    assert abs(float(stick.force[0])) < 0.8 * float(stick.force[1])  # still inside the cone
    backward = solve(Phase.SLIDE_BACKWARD)
    assert not backward.consistent and np.all(np.isfinite(np.asarray(backward.force)))
    assert float(backward.slide_margin) < 0.0
    assert solve(Phase.SLIDE_FORWARD).consistent
    released = solve(Phase.SLIDE_BACKWARD, slip=True)  # leaving the cone backward
    assert int(released.phase) == int(Phase.FREE) and np.all(np.asarray(released.force) == 0)
    assert float(released.foot_acceleration[1]) > 0.0  # the free foot rises

    # reverse mode stays finite here in every phase, the impossible slide's branch included
    def total(mu, phase):
        dm = d.set("mu", mu)
        cd = contact_dynamics(dm, consts, q, qd, Q, jnp.asarray(int(phase)), anchor, 20.0)
        return jnp.sum(cd.force) + jnp.sum(cd.qdd)

    for phase in Phase:
        g = float(jax.grad(total)(jnp.asarray(0.8), phase))
        assert math.isfinite(g), phase


def test_foot_jacobian_and_bias_term_match_autodiff():
    from strider_jax.physics.contact import foot_bias_acceleration, foot_jacobian

    d = make_design(l3=0.8, l4=1.1)
    rng = np.random.default_rng(2)
    q, qd = jnp.asarray(rng.uniform(-3, 3, 4)), jnp.asarray(rng.normal(size=4))
    J = foot_jacobian(d, q)
    np.testing.assert_allclose(J, jax.jacfwd(lambda q: foot_position(d, q))(q), rtol=1e-12)
    np.testing.assert_allclose(J @ qd, foot_velocity(d, q, qd), rtol=1e-12)
    jdot_qd = jax.jvp(lambda q: foot_jacobian(d, q) @ qd, (q,), (qd,))[1]
    np.testing.assert_allclose(foot_bias_acceleration(d, q, qd), jdot_qd, rtol=1e-12,
                               atol=1e-12)


def test_no_penetration(runs):
    _, solution, _, feet, _ = runs
    valid = np.asarray(solution.trajectory.valid)
    # the contact holds at the acceleration level (Baumgarte): drift stays at the nanometre
    # level, 2e-9 m as design 4's normal force reaches ~7.8 kN
    assert feet[..., 1][valid].min() >= -5e-9
    assert np.all(feet[..., 1][valid] <= 1.0)


def test_normal_force_is_nonnegative_until_liftoff(runs):
    _, solution, _, _, _ = runs
    lifted = slid = 0
    for i in range(N):
        s = _valid(solution, i)
        force, phase = s["contact_force"], s["contact_phase"]
        on_ground = phase != int(Phase.FREE)
        assert np.all(force[on_ground, 1] >= 0.0), i
        free = np.flatnonzero(~on_ground)
        if free.size:
            lifted += 1
            first = free[0]
            assert np.all(~on_ground[first:]), i  # no return to the ground
            assert np.all(force[first:] == 0.0), i
            assert float(solution.result.liftoff_time[i]) == pytest.approx(s["t"][first])
        slide = (phase == int(Phase.SLIDE_FORWARD)) | (phase == int(Phase.SLIDE_BACKWARD))
        mu = float(_columns()["mu"][i])
        # sticking inside the friction cone (but where it ended jammed), sliding on its edge
        stick = phase == int(Phase.STICK)
        jammed = (Failure(int(solution.result.failure[i])) is Failure.NO_LIFTOFF
                  and s["t"][-1] < CONFIG.t_max)
        stick[-1] &= not jammed
        assert np.all(np.abs(force[stick, 0]) <= mu * force[stick, 1] + 1e-9), i
        np.testing.assert_allclose(np.abs(force[slide, 0]), mu * force[slide, 1], rtol=1e-12,
                                   atol=1e-12)
        # ... and against the slide (the edge's magnitude holds for either sign)
        assert np.all(force[phase == int(Phase.SLIDE_FORWARD), 0] <= 0.0), i
        assert np.all(force[phase == int(Phase.SLIDE_BACKWARD), 0] >= 0.0), i
        slid += int(slide.sum())
    assert lifted >= 8 and slid > 0


def test_energy_balance(runs):
    """E(t) - E(0) = W_act(t) + W_contact(t) (fp64, dt = 1 ms), within 1e-6 of the motion's
    energy scale: the largest of max T, max |E - E(0)| and max |W| (a design with k = 0
    exchanges almost no energy, while T and V trade several joules)."""
    _, solution, _, _, energy = runs
    worst = 0.0
    for i in range(N):
        v = np.asarray(solution.trajectory.valid[i])
        kinetic, total = energy[i][v, 0], energy[i][v, 1]
        change = total - total[0]
        work = _valid(solution, i)["work"]
        scale = max(kinetic.max(), np.abs(change).max(), np.abs(work).max())
        assert scale > 0.1, i
        error = np.abs(change - work.sum(axis=1)).max() / scale
        assert error <= 1e-6, (i, error)
        worst = max(worst, error)
        assert np.all(np.diff(work[:, 1]) <= 1e-9 * scale), i  # friction only takes energy
    assert worst > 0.0


def test_slide_distance_is_the_path_slid(runs):
    _, solution, _, feet, _ = runs
    s = _valid(solution, 1)  # mu = 0: the foot slides from release to lift-off
    x = feet[1][np.asarray(solution.trajectory.valid[1]), 0]
    sliding = s["contact_phase"][:-1] >= int(Phase.SLIDE_FORWARD)
    path = np.abs(np.diff(x))[sliding].sum()
    slid = float(solution.result.slide_distance[1])
    assert slid > 0.1
    assert slid == pytest.approx(path, rel=1e-12)


def test_batch_order_does_not_matter(runs):
    """vmap: reversing the batch reverses every result (no cross-talk between designs)."""
    design, solution, _, _, _ = runs
    flipped = simulate(jax.tree.map(lambda x: x[::-1], design), CONFIG)
    for name, value in solution.result.to_dict().items():
        np.testing.assert_array_equal(np.asarray(getattr(flipped.result, name))[::-1],
                                      np.asarray(value), err_msg=name)


def test_contact_force_figure(runs):
    from strider_jax.physics.simulate import Solution
    from strider_jax.plots.contact import contact_force_figure
    from strider_jax.tables.kinematics import step_frames

    design, solution, _, _, _ = runs
    i = 1  # slides, lifts off, steps
    one = Solution(result=_row(solution.result, i), trajectory=_row(solution.trajectory, i))
    fig = contact_force_figure(step_frames(_row(design, i), one))
    forces, foot = fig.axes
    s = _valid(solution, i)
    np.testing.assert_array_equal(forces.lines[0].get_ydata(), s["contact_force"][:, 1])
    np.testing.assert_array_equal(forces.lines[1].get_ydata(), s["contact_force"][:, 0])
    assert "lift-off" in forces.get_title() and forces.patches  # the slide is shaded
    assert len(foot.lines) >= 2
    with pytest.raises(ValueError, match="save_trajectory"):
        step_frames(_row(design, i), Solution(result=one.result, trajectory=None))
    with pytest.raises(ValueError, match="one design"):
        step_frames(design, solution)


def test_lenient_mode_reports_no_contact():
    r = simulate(make_design(), Config(contact="lenient")).result
    assert float(r.liftoff_time) == 0.0 and float(r.slide_distance) == 0.0


def test_switch_time_gradient():
    """jax.grad through a located switch: one RK4 step of a sliding foot that lifts off
    inside it, d(lift-off time)/dk against central differences (the gradient through a
    whole step is the slow test below)."""
    from strider_jax.core.types import ContactState, State
    from strider_jax.physics.model import foot_height_rate
    from strider_jax.physics.modes.liftoff import liftoff_dynamics as _liftoff_eval
    from strider_jax.physics.modes.liftoff import step as _step_liftoff

    config = Config(contact="liftoff")
    base = make_design(mu=0.0)
    # the sliding foot ~0.4 ms before this design lifts off (at 0.4354 s)
    r = simulate_reference({"mu": 0.0, "contact": "liftoff", "t_max": 0.4350})
    assert r.failure == "no_liftoff"
    q0, qd0 = jnp.asarray(r.q[-1]), jnp.asarray(r.qd[-1])
    forward = float(foot_velocity(base, q0, qd0)[0]) > 0.0
    phase = jnp.asarray(int(Phase.SLIDE_FORWARD if forward else Phase.SLIDE_BACKWARD))

    @jax.jit
    def released(y):
        anchor = foot_position(base, y[:4])[0]
        ev = _liftoff_eval(base, chain_constants(base), config, y, phase, anchor)
        zero = jnp.zeros(())
        return State(
            y=y, f=ev.f, t=zero, step=jnp.zeros((), jnp.int32),
            foot=foot_height_rate(base, y[:4], y[4:8]), armed=jnp.zeros((), bool),
            failure=jnp.asarray(-1, jnp.int32), lowest_unarmed=zero, clearance=zero,
            clearance_time=zero, peaks=jnp.zeros(6),
            contact=ContactState(phase=ev.phase, anchor=anchor, signals=ev.signals,
                                 a_x=ev.a_x, liftoff_time=zero, slide_distance=zero,
                                 slide_margin=ev.slide_margin))

    state = released(jnp.concatenate([q0, qd0, jnp.zeros(2)]))

    def step(k):
        design = base.set("k", k)
        new = _step_liftoff(design, chain_constants(design), state, config)
        return new.contact.liftoff_time, new.contact.phase

    k = jnp.asarray(5.0)
    f = jax.jit(step)
    t_lift, new_phase = f(k)
    assert int(new_phase) == int(Phase.FREE) and 0.0 < float(t_lift) < 1e-3
    grad = float(jax.jit(jax.grad(lambda k: step(k)[0]))(k))
    h = 1e-4
    fd = float((f(k + h)[0] - f(k - h)[0]) / (2 * h))
    assert grad != 0.0 and math.isfinite(grad)
    assert grad == pytest.approx(fd, rel=1e-5)


def test_grad_of_cost_matches_central_differences():
    """Reverse mode through stick, slide, lift-off and touchdown (~35 s on 2 CPU cores)."""
    config = Config(contact="liftoff", early_exit=False, t_max=1.6)
    names = ("k", "mu", "c4")

    def cost(x):
        design = make_design(mu=0.2)
        for name, value in zip(names, x, strict=True):
            design = design.set(name, value)
        return simulate_step(design, config).result.cost

    assert_grad_matches_central_differences(cost, jnp.array([5.0, 0.2, 0.42]), names)


@pytest.mark.parametrize(("changes", "name"), [
    ({"baumgarte": -1.0}, "baumgarte"),
    ({"baumgarte": 1e6}, "baumgarte"),
    ({"switch_steps": -1}, "switch_steps"),
    ({"contact": "sticky"}, "contact"),
])
def test_invalid_config_raises(changes, name):
    with pytest.raises(ValueError, match=name):
        Config(**changes)


@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_invalid_mu_raises(value):
    with pytest.raises(ValueError, match="mu"):
        make_design(mu=value)


def test_kernel_engine_agrees_with_xla(runs):
    """The kernel engine (``tests/test_kernel.py``) on these designs: the XLA engine's
    failure codes and every metric to 1e-9 relative (1e-12 absolute), fp64."""
    from strider_jax.engines.kernel.engine import simulate_kernel

    design, solution = runs[0], runs[1]
    got = simulate_kernel(design, CONFIG.replace(save_trajectory=False, engine="kernel"))
    np.testing.assert_array_equal(np.asarray(got.failure), np.asarray(solution.result.failure))
    for name in METRIC_NAMES:
        np.testing.assert_allclose(np.asarray(getattr(got, name)),
                                   np.asarray(getattr(solution.result, name)), rtol=1e-9,
                                   atol=1e-12, err_msg=name)
