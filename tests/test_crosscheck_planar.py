"""The planar chain in MuJoCo against the JAX model (issue 6, part 1)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from strider_jax import Config, Failure, make_design
from strider_jax.core.design import default_design, stack_designs
from strider_jax.crosscheck import designs as design_sets
from strider_jax.crosscheck import planar
from strider_jax.crosscheck.mjcf_planar import SITES, planar_mjcf, planar_model
from strider_jax.crosscheck.mjcf_tripod import tripod_mjcf
from strider_jax.physics.control import joint_torques
from strider_jax.physics.model import chain_constants, joint_positions, mass_matrix

mujoco = pytest.importorskip("mujoco")

# The CLI builds exactly this batch for `strider crosscheck --n 4` (perturb, seed 0), so the
# compiled JAX program is shared with tests/test_crosscheck_cli.py.
N_DESIGNS = 4


def _batch(n: int = N_DESIGNS, seed: int = 0):
    """The paper's design, then perturbed ones, the last with knee damping and a rotator
    torque limit that saturates (the knee motor and the limits act in both models: a
    knee motor of the wrong sign is 140 rad off, none of the other designs sees it)."""
    extra = design_sets.perturbed_designs(n - 1, seed=seed, base=make_design())
    singles = [make_design()] + [jax.tree.map(lambda x, i=i: x[i], extra)
                                 for i in range(n - 1)]
    singles[-1] = singles[-1].set("b_knee", 0.2).set("tau_max_rotator", 1.5)
    return stack_designs(singles)


@pytest.fixture(scope="module")
def report():
    return planar.crosscheck_planar(_batch(), Config(contact="lenient"), engines=("c",))


@pytest.mark.parametrize("name,value", [("m3", -1.0), ("c4", 2.0), ("l2", float("nan"))])
def test_invalid_design_raises_before_mjcf(name, value):
    bad = default_design().set(name, value)
    with pytest.raises(ValueError, match=name):
        planar_mjcf(bad)
    with pytest.raises(ValueError, match=name):
        tripod_mjcf(bad)


def test_batched_design_and_bad_dt_raise():
    with pytest.raises(ValueError, match="single design"):
        planar_mjcf(stack_designs([make_design(), make_design()]))
    with pytest.raises(ValueError, match="dt"):
        planar_mjcf(make_design(), dt=0.5)


def test_mjcf_kinematics_and_mass_matrix_match_model():
    design = make_design(l3=0.7, c4=0.5, m2=3.0, I4=0.2)
    model = planar_model(design)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    consts = chain_constants(design)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, 4)
        data.qpos[:] = np.diff(q, prepend=0.0)
        mujoco.mj_forward(model, data)
        sites = np.array([data.site(s).xpos for s in SITES])
        assert np.allclose(sites[:, 1], 0.0, atol=1e-15)
        expected = np.asarray(joint_positions(design, jnp.asarray(q)))
        np.testing.assert_allclose(sites[:, [0, 2]], expected, atol=1e-12)
        full = np.zeros((4, 4))
        mujoco.mj_fullM(model, data, full)
        # qpos = T^-1 q with T lower-triangular ones: M_rel = T^T M_abs T
        t = np.tril(np.ones((4, 4)))
        m_abs = np.asarray(mass_matrix(consts, jnp.asarray(q)))
        np.testing.assert_allclose(full, t.T @ m_abs @ t, rtol=1e-12, atol=1e-12)


def test_torques_np_matches_controller():
    design = make_design(tau_max_rotator=0.5, tau_max_flexure=3.0, b_knee=0.7, phi0=0.1)
    v = planar.design_values(design)
    rng = np.random.default_rng(0)
    for _ in range(20):
        q, qd = rng.normal(size=4), rng.normal(size=4) * 3
        tau = joint_torques(design, jnp.asarray(q), jnp.asarray(qd))
        np.testing.assert_allclose(planar.torques_np(v, q, qd),
                                   [tau.rotator, tau.flexure, tau.knee], rtol=1e-14, atol=1e-14)


def test_planar_agrees_with_mujoco_c(report):
    c = report.checks["mujoco_c_f64"]
    ok = report.failure != int(Failure.INFEASIBLE_START)
    assert ok.sum() >= 3
    assert report.failure[0] == int(Failure.OK)
    assert np.nanmax(c.max_angle_error_rad) <= planar.ANGLE_TOL_C
    np.testing.assert_array_equal(c.failure[ok], report.failure[ok])
    td = c.touchdown_time_error_s[np.isfinite(c.touchdown_time_error_s)]
    assert td.size >= 1 and np.abs(td).max() <= 1e-9 < report.config.dt
    # the whole step was compared, not a prefix
    assert c.compared_samples[0] == len(report.jax_rollouts[0].t) - 1
    assert c.compared_samples[0] * report.config.dt > 0.6


def test_json_has_issue_keys(report):
    js = report.to_json()
    for row in js["designs"]:
        assert {"max_angle_error_rad", "touchdown_time_error_s", "failure"} <= set(row)
    assert js["total"]["max_angle_error_rad"] <= planar.ANGLE_TOL_C
    assert js["total"]["engines"]["mujoco_c_f64"]["touchdown_within_dt"] is True


def test_event_rule_reproduces_jax_touchdown(report):
    # the host event rule on MuJoCo C's rollout gives the JAX step time; on the JAX
    # trajectory without its last sample it finds the step still running
    v = planar.design_values(jax.tree.map(lambda x: x[0], report.design))
    roll = report.jax_rollouts[0]
    grid = planar.Rollout(t=roll.t[:-1], q=roll.q[:-1], qd=roll.qd[:-1])
    c_roll = report.engine_rollouts["mujoco_c_f64"][0]
    ev = planar.detect_events(v, c_roll, report.config)
    assert ev.failure == int(Failure.OK)
    assert abs(ev.step_time - report.step_time[0]) < 1e-12
    assert planar.detect_events(v, grid, report.config).failure == planar.RUNNING
    # a t_max between two steps, just before the touchdown: no_touchdown, as in JAX
    early = report.config.replace(t_max=round(report.step_time[0] - 2e-4, 6))
    assert planar.detect_events(v, c_roll, early).failure == int(Failure.NO_TOUCHDOWN)


def test_mjx_models_batch_in_one_group():
    # only the design-dependent arrays get a batch axis: one compiled program for all
    from strider_jax.crosscheck._common import batch_models, model_axes, split_designs

    models = [planar_model(d) for d in split_designs(_batch(3, seed=5))]
    groups = batch_models(models, np.float64).groups
    assert len(groups) == 1
    idx, model, axes = groups[0]
    np.testing.assert_array_equal(idx, [0, 1, 2])
    batched = model_axes(model, axes)
    assert batched.body_mass == 0 and batched.body_pos == 0 and batched.body_inertia == 0
    assert batched.jnt_axis is None and batched.opt.timestep is None
    assert model.body_mass.shape == (3, 5)


@pytest.mark.slow
def test_mjx_f64_batch_agrees_with_c():
    batch = _batch(3, seed=5)
    config = Config(contact="lenient", control_hold="zoh")
    q0, ok = planar.start_angles(batch)
    assert ok.all()
    rolls = planar.rollout_mjx(batch, config, "f64", q0=q0, n_steps=120)
    for b, roll in enumerate(rolls):
        single = jax.tree.map(lambda x, b=b: x[b], batch)
        ref = planar.rollout_c(single, config, q0=q0[b], n_steps=120)
        assert roll.q.shape == ref.q.shape == (121, 4)
        assert np.abs(roll.q - ref.q).max() < 1e-12
        assert np.abs(roll.q[-1] - roll.q[0]).max() > 1e-2  # it moved


@pytest.mark.slow
def test_mjx_f32_floor_and_f64_over_whole_step():
    rep = planar.crosscheck_planar(make_design(), Config(contact="lenient"),
                                   engines=("mjx64", "mjx32"))
    e64 = rep.checks["mjx_f64"].max_angle_error_rad[0]
    e32 = rep.checks["mjx_f32"].max_angle_error_rad[0]
    assert e64 <= planar.ANGLE_TOL_C
    assert 1e-8 < e32 < 1e-4  # a real float32 run, with a floor of a few 1e-6 rad
    assert abs(rep.checks["mjx_f32"].touchdown_time_error_s[0]) < rep.config.dt


@pytest.mark.slow
def test_33_designs_over_whole_step():
    batch = _batch(33, seed=11)
    rep = planar.crosscheck_planar(batch, Config(contact="lenient"), engines=("c",))
    c = rep.checks["mujoco_c_f64"]
    assert np.isfinite(c.max_angle_error_rad).sum() >= 25
    assert np.nanmax(c.max_angle_error_rad) <= planar.ANGLE_TOL_C
    td = c.touchdown_time_error_s[np.isfinite(c.touchdown_time_error_s)]
    assert np.abs(td).max() < rep.config.dt


@pytest.mark.slow
def test_zoh_difference_is_first_order_in_dt():
    # two step sizes (each compiles two trajectory programs): 0.986 measured, 2026-12-25
    study = planar.control_hold_study(make_design(), dts=(2e-3, 1e-3))
    assert 0.8 < study["order"] < 1.2
    at_1ms = next(r for r in study["rows"] if r["dt"] == 1e-3)
    assert 1e-4 < at_1ms["max_angle_diff_rad"] < 2e-3
