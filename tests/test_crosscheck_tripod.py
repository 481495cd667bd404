"""The 3D tripod with ground contact (issue 6, part 2), in MuJoCo C."""

from __future__ import annotations

import numpy as np
import pytest

from strider_jax import Failure, make_design
from strider_jax.crosscheck import mjcf_tripod
from strider_jax.crosscheck.mjcf_tripod import InfeasibleStart, TripodOptions, tripod_model
from strider_jax.crosscheck.planar import start_angles
from strider_jax.crosscheck.tripod import (
    REPORT_KEYS,
    crosscheck_tripod,
    rollout_tripod_c,
    tripod_step,
)
from strider_jax.physics.model import com_position

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def no_swing_contact():
    """The 3D step with the swing foot passing through the floor, beside the planar one."""
    return crosscheck_tripod(make_design(), TripodOptions(swing_contact=False, t_max=1.0))


def test_model_loads_in_release_pose():
    design = make_design()
    model = tripod_model(design)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    assert (model.nq, model.nv, model.nu, model.neq) == (19, 18, 4, len(mjcf_tripod.LOCKED))
    assert model.body_subtreemass[1] == pytest.approx(float(design.mass.sum()), rel=1e-12)
    q0 = start_angles(design)[0][0]
    com = np.asarray(com_position(design, q0))
    np.testing.assert_allclose(data.subtree_com[1][[0, 2]], com, atol=1e-12)
    assert abs(data.subtree_com[1][1]) < 1e-12
    foot = data.site("F").xpos
    assert abs(foot[2]) < 1e-12 and foot[0] < 0.0
    left, right = data.site("SL").xpos, data.site("SR").xpos
    np.testing.assert_allclose(left, right * [1, -1, 1], atol=1e-15)
    assert data.ncon == 3  # three feet touching the floor


def test_invalid_inputs_raise():
    with pytest.raises(InfeasibleStart, match="infeasible_start"):
        tripod_model(make_design(l3=0.5, l4=0.5))
    for field, value in (("friction", 0.0), ("dt", 0.01), ("mode", "walk"),
                         ("timeconst", 1e-4), ("foot_radius", -1.0)):
        with pytest.raises(ValueError, match=field):
            TripodOptions(**{field: value})


def test_stands_still_with_cg_inside_tripod():
    design = make_design(cg_offset=-0.05)
    roll = rollout_tripod_c(design, TripodOptions(mode="hold", t_max=0.5))
    assert len(roll.t) == 1000
    hub = roll.qpos[:, :3]
    assert np.abs(hub - hub[0]).max() < 1e-3  # settles into the soft contacts only
    speed = np.abs(hub[-1] - hub[-101]).max() / (100 * roll.options.dt)
    assert speed < 1e-3  # m/s: at rest up to the creep of MuJoCo's soft friction
    for foot in ("touch_F", "touch_SL", "touch_SR"):
        assert roll.sensor(foot)[-1, 0] > 1.0  # all three feet carry load
    step = tripod_step(design, roll)
    assert step.stance_slip < 1e-4 and step.failure == int(Failure.NO_TOUCHDOWN)


def test_tips_over_with_cg_outside_when_held():
    roll = rollout_tripod_c(make_design(cg_offset=0.05), TripodOptions(mode="hold", t_max=0.5))
    hub = roll.qpos[:, :3]
    assert hub[-1, 0] - hub[0, 0] > 0.02  # falls forward over the stance line
    assert roll.sensor("touch_F")[-1, 0] == 0.0  # the swing foot has left the ground


def test_release_without_swing_contact_reproduces_planar_step(no_swing_contact):
    rep = no_swing_contact
    step, planar = rep.steps[0], rep.planar_rollouts[0]
    assert step.stepped and step.failure == int(Failure.OK)
    assert abs(step.step_time - float(rep.planar.step_time[0])) < 2e-3
    assert abs(step.stride - float(rep.planar.stride[0])) < 5e-3
    assert abs(step.max_clearance - float(rep.planar.max_clearance[0])) < 5e-3
    # sagittal angles on the planar grid (dt 1 ms = 2 MuJoCo steps)
    q3d = step.q[::2]
    n = min(len(q3d), len(planar.q) - 1)
    assert n > 600
    assert np.abs(q3d[:n] - planar.q[:n]).max() < 5e-3
    # the hub flipped forward about the stance rotators and the swing leg swung through
    assert step.q[-1, 1] - step.q[0, 1] > 1.0
    assert step.end_spacing > 0.1 and step.stance_slip < 1e-3


def test_swing_foot_contact_report():
    design = make_design()
    roll = rollout_tripod_c(design, TripodOptions(t_max=0.4))
    step = tripod_step(design, roll)
    js = step.to_json()
    assert set(REPORT_KEYS) | {"failure"} == set(js)
    # the planar model lets this foot dip 6 cm into the floor; in 3D the floor holds it,
    # so it stays on the ground, loaded, and slides only a little
    assert step.swing_foot_ground_time > 0.1
    assert step.swing_foot_max_force > 1.0
    assert 0.0 <= step.swing_foot_drag < 0.05
    assert np.isfinite(step.stance_slip) and step.min_stance_force > 0.0


@pytest.mark.slow
def test_mjx_tripod_batch_matches_c():
    from strider_jax.core.design import stack_designs
    from strider_jax.crosscheck.tripod import rollout_tripod_mjx

    options = TripodOptions(t_max=0.1)
    designs = [make_design(), make_design(l3=0.6, c4=0.5)]
    rolls = rollout_tripod_mjx(stack_designs(designs), options, "f64")
    for design, roll in zip(designs, rolls, strict=True):
        ref = rollout_tripod_c(design, options)
        n = min(len(ref.t), len(roll.t))
        assert n == 200
        pos = [roll.slices[f"pos_{s}"] for s in ("H", "F", "SL")]
        for sl in pos:
            assert np.abs(roll.obs[:n, sl] - ref.obs[:n, sl]).max() < 1e-10
        assert np.abs(roll.obs[:n] - ref.obs[:n]).max() < 1e-6  # touch forces in N


def test_json_design_ids_are_the_given_ids():
    """Every design_id of the 3D report (rows, disagreements, largest rank gaps) is the
    caller's id, not the row position (``strider crosscheck --from DIR --json``)."""
    import dataclasses
    from types import SimpleNamespace

    from strider_jax.crosscheck.tripod import TripodCrosscheck, _infeasible

    cost3d = [1.0, 2.0, 3.0, 4.0, 5.0]
    steps = [dataclasses.replace(_infeasible(), failure=int(Failure.OK), stepped=True, cost=c)
             for c in cost3d]
    steps[4] = _infeasible()  # did not step in 3D: an outcome disagreement
    planar = SimpleNamespace(failure=np.zeros(5, int), cost=np.array([4.0, 3.0, 2.0, 1.0, 9.0]),
                             **{k: np.zeros(5) for k in (
                                 "step_time", "stride", "max_clearance", "impact_vx",
                                 "impact_vy", "end_lean_deg", "initial_penetration")})
    report = TripodCrosscheck(design=None, options=TripodOptions(), engine="c", steps=steps,
                              planar=planar, planar_rollouts=[])
    ids = [70, 71, 72, 73, 74]
    js = report.to_json(ids)
    assert [d["design_id"] for d in js["designs"]] == ids
    assert js["total"]["outcome_disagreements"] == [74]
    gaps = js["total"]["cost_rank_correlation"]["largest_rank_gaps"]
    assert {g["design_id"] for g in gaps} <= {70, 71, 72, 73}
    for g in gaps:
        i = ids.index(g["design_id"])
        assert (g["cost_3d"], g["cost_planar"]) == (cost3d[i], planar.cost[i])
        assert g["rank_3d"] == i and g["rank_planar"] == 3 - i
    assert [d["design_id"] for d in report.to_json()["designs"]] == [0, 1, 2, 3, 4]


def test_a_blow_up_is_diverged_not_a_restart_from_the_release_pose():
    """A flexure damping of 2000 N m s/rad makes the explicit 3D step unstable at once:
    MuJoCo's auto-reset put the release pose back and went on (``landed_behind`` at
    3 ms; at 1e5 ``ok``, a stride of -139 m, with the reset off and no check): it is off,
    and MuJoCo's instability warnings end the rollout as ``diverged``."""
    options = TripodOptions(swing_contact=False, t_max=0.2)
    for kd in (2000.0, 1e5):
        step = tripod_step(make_design(kd=kd), rollout_tripod_c(make_design(kd=kd), options))
        assert step.failure == int(Failure.DIVERGED) and not step.stepped, kd
    assert tripod_step(make_design(), rollout_tripod_c(make_design(), options)).failure != int(
        Failure.DIVERGED)


def test_mjx_gives_a_design_without_a_jointed_release_its_code_as_c_does():
    """The paper's design cannot reach the ground with jointed stance legs: MuJoCo C says
    ``infeasible_start``; the MJX path raised ``InfeasibleStart`` for the whole batch."""
    pytest.importorskip("mujoco.mjx")
    options = TripodOptions(stance_legs="jointed", t_max=0.05)
    for engine in ("c", "mjx64"):
        report = crosscheck_tripod(make_design(), options, engine=engine)
        assert [s.failure for s in report.steps] == [int(Failure.INFEASIBLE_START)], engine
