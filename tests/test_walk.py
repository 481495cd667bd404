"""Walks of the 3D tripod (issue 26): path rule, step-to-step map solver, one-step
equality with the 3D single step (rod legs: bit-identical; jointed legs: within a stated
tolerance), the settle, the posture reset (torques, the change of roles, its failure code),
falls, ``front --walk`` and bad input. Coarse timestep (1-2 ms), one or two steps, one
settled model shared: the file runs in about 25 s of CPU."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from strider_jax import make_design
from strider_jax.cli import main
from strider_jax.crosscheck import walk as W
from strider_jax.crosscheck.mjcf_tripod import TripodOptions
from strider_jax.crosscheck.tripod import rollout_tripod_c, tripod_step

pytest.importorskip("mujoco")

# A main-job front design (design 495 of sweeps/valid_region.toml's front, rounded) whose
# first 3D step lands softly (tip_energy_ratio 0.15), settles on its three feet and leaves
# a landing triangle acute at the next stance pair; with rod legs the simulated reset
# cannot reach the next release (reset_joint_limit: the old stance leg's horizontal hip
# link leaves it too short for the swing role).
STEPPER = dict(l3=0.9411, l4=0.8362, c4=0.1127, k=7.581, shank_angle0_deg=-19.25,
               cg_offset=0.00345, tau_max_rotator=50.0, tau_max_flexure=200.0)
COARSE = TripodOptions(dt=1e-3, t_max=1.5)
# Design 343 of the same front (rounded): with jointed legs its first step settles and the
# simulated reset reaches the next release (at 2 ms as at 0.5 ms).
RESETTER = dict(l3=0.9702, l4=0.8439, c4=0.1101, k=7.494, shank_angle0_deg=-17.41,
                cg_offset=0.00102, tau_max_rotator=50.0, tau_max_flexure=200.0)
ROD = W.WalkOptions(tripod=COARSE, legs="rod")


@pytest.fixture(scope="module")
def one_step():
    return W.walk(make_design(**STEPPER), steps=1, options=ROD)


@pytest.fixture(scope="module")
def settled():
    """The first step of STEPPER, settled on its three feet (model and state kept)."""
    design = make_design(**STEPPER)
    v, q = W._start(design)
    options = W.WalkOptions(tripod=COARSE)
    run = W._run_step(design, v, W._first_triangle(v, q, COARSE), q, options)
    return design, v, options, run


def test_path_letters_and_bad_paths():
    assert W.path_letters("straight", 5) == "LRLR"
    assert W.path_letters("left", 3) == "LL"
    assert W.path_letters("Right", 2) == "R"
    assert W.path_letters("lrr", 3) == "LR"
    assert W.path_letters("straight", 1) == ""
    for path, steps, words in (("zigzag", 3, "straight|left|right"), ("LX", 3, "L/R"),
                               ("L", 4, "need 3")):
        with pytest.raises(ValueError, match=words):
            W.path_letters(path, steps)
    for steps in (0, -2, 1.5, True):
        with pytest.raises(ValueError, match="steps"):
            W.path_letters("straight", steps)


def _ideal_landing(origin, heading, tri):
    """Feet (L, R, S) world after an ideal step: the swing foot lands on the mirror image of
    its release point, ``d`` ahead of the stance line."""
    local = np.array([[0.0, tri.e + tri.w], [0.0, tri.e - tri.w], [tri.d, 0.0]])
    c, s = math.cos(heading), math.sin(heading)
    return local @ np.array([[c, s], [-s, c]]) + origin


def test_straight_path_of_identical_steps_keeps_its_heading():
    w = 0.3
    tri = W.Triangle(w=w, d=math.sqrt(3.0) * w, e=0.0)
    origin, heading, headings = np.zeros(2), 0.0, [0.0]
    for letter in W.path_letters("straight", 7):
        origin, heading, tri, _ = W._next_frame(_ideal_landing(origin, heading, tri), letter)
        headings.append(heading)
        np.testing.assert_allclose([tri.w, tri.d, tri.e], [w, math.sqrt(3.0) * w, 0.0],
                                   atol=1e-12)
    deg = np.degrees(headings)
    np.testing.assert_allclose(deg[2:], deg[:-2], atol=1e-9)  # step k+2 heads as step k
    np.testing.assert_allclose(np.diff(deg), [60.0, -60.0] * 3, atol=1e-9)
    turns = [0.0]
    o, h, t = np.zeros(2), 0.0, W.Triangle(w=w, d=math.sqrt(3.0) * w, e=0.0)
    for letter in W.path_letters("left", 4):
        o, h, t, _ = W._next_frame(_ideal_landing(o, h, t), letter)
        turns.append(h)
    np.testing.assert_allclose(np.diff(np.degrees(np.unwrap(turns))), 60.0, atol=1e-9)


def test_fixed_point_of_an_affine_map():
    a = np.array([[0.5, 0.2, 0.0], [0.0, -0.3, 0.1], [0.0, 0.0, 1.2]])
    star = np.array([0.3, 0.5, -0.1])
    x, res, jac, _, why = W.fixed_point(lambda x: (star + a @ (x - star), "ok"),
                                        np.zeros(3), h=1e-3, iterations=4, tol=1e-10)
    assert why == "ok" and res < 1e-10
    np.testing.assert_allclose(x, star, atol=1e-9)
    np.testing.assert_allclose(jac, a, atol=1e-9)
    x, res, jac, it, why = W.fixed_point(lambda x: (None, "fell"), np.zeros(3))
    assert why == "fell" and it == 1 and math.isnan(res) and np.isnan(jac).all()
    # a failure at the second iterate keeps the first iterate's Jacobian and residual
    def near_start(x):
        if np.allclose(x, 0.0, atol=0.01):
            return star + a @ (x - star), "ok"
        return None, "bad_triangle"

    x, res, jac, it, why = W.fixed_point(near_start, np.zeros(3), h=1e-3, tol=1e-10)
    assert why == "bad_triangle" and it == 2
    np.testing.assert_allclose(x, 0.0)
    np.testing.assert_allclose(jac, a, atol=1e-9)
    assert res == pytest.approx(float(np.linalg.norm(star - a @ star)))


def test_release_rules_meet_the_design_release_and_keep_their_quantity():
    """At the design's own d both release rules give its start pose; at another d the
    shank rule keeps q_4, the cg rule keeps cg_offset (and both put the foot on d)."""
    design = make_design(**STEPPER)
    v, q = W._start(design)
    d = W._first_triangle(v, q, COARSE).d
    l1, l2, l3, l4 = v.length
    for keep in ("shank", "cg"):
        np.testing.assert_allclose(W.release_angles(v, d, q, keep), q, atol=1e-9)
        a = W.release_angles(v, d - 0.02, q, keep)
        foot = l1 * np.sin(a[0]) + (l2 + l3) * np.sin(a[1]) + l4 * np.sin(a[3])
        assert foot == pytest.approx(-(d - 0.02), abs=1e-9) and a[1] == a[2]
        if keep == "shank":
            assert a[3] == q[3] and W._release_cg(v, a) > v.scalar("cg_offset") + 0.01
        else:
            assert W._release_cg(v, a) == pytest.approx(v.scalar("cg_offset"), abs=1e-9)
            assert abs(a[3] - q[3]) > 0.01


def test_first_step_of_a_walk_is_the_3d_single_step(one_step):
    design = make_design(**STEPPER)
    today = tripod_step(design, rollout_tripod_c(design, COARSE))
    step = one_step.steps[0].step
    assert today.stepped and step.stepped
    for key in ("step_time", "stride", "impact_vx", "impact_vy", "max_clearance",
                "end_lean_deg", "cost"):
        assert getattr(step, key) == getattr(today, key), key
    first = one_step.steps[0]
    assert first.heading == 0.0 and first.stride == today.stride


def _landing(design, options):
    """Step time [s], stride [m] and landing triangle (sides (3,) [m], angles (3,) [deg])
    of the 3D step phase with tripod ``options``."""
    roll = rollout_tripod_c(design, options)
    step = tripod_step(design, roll)
    feet = np.array([roll.sensor(f"pos_{s}")[-1][:2] for s in ("SL", "SR", "F")])
    sides, angles = W._triangle_shape(feet)
    return step, sides, angles


# Jointed legs against the rod model, the walk's first step against today's 3D single step
# at the default 0.5 ms: the locks are the same rigid stance legs, but a locked abductor
# about the hub plane's normal instead of the vertical is a soft constraint (time constant
# 4 ms) along another axis, so the step moves by 0.2-0.5 % here (STEPPER, design 343; 3-6 %
# at 1 ms). Tolerance: 1 % of step time and stride, 1 cm and 1 deg on the landing triangle.
# Not every design stays within it: where the swing foot stays on the ground longer after
# release the step moves more (unrounded design 495: 6 % stride; docs/model.md, Walking 9).
JOINTED_TOL = dict(step=0.01, side=0.01, angle=1.0)


@pytest.mark.parametrize("params", [STEPPER, RESETTER], ids=["495", "343"])
def test_jointed_first_step_is_close_to_the_3d_single_step(params):
    design = make_design(**params)
    fine = TripodOptions(t_max=0.9)
    walk_model = W._tripod(W.WalkOptions(tripod=fine))  # its extra motors (ctrl 0) left out
    assert (walk_model.abductor_axis, walk_model.stance_legs) == ("body", "rod")
    today, sides0, angles0 = _landing(design, fine)
    step, sides, angles = _landing(design, walk_model)
    assert today.stepped and step.stepped
    assert step.step_time != today.step_time  # not bit-identical: see JOINTED_TOL
    for key in ("step_time", "stride"):
        assert getattr(step, key) == pytest.approx(getattr(today, key),
                                                   rel=JOINTED_TOL["step"]), key
    np.testing.assert_allclose(sides, sides0, atol=JOINTED_TOL["side"])
    np.testing.assert_allclose(angles, angles0, atol=JOINTED_TOL["angle"])


def test_jointed_reset_reaches_the_next_release():
    """Jointed legs: the landed step's reset carries the hub to the next release (CG 5 cm
    behind the next stance line), every hinge PD-driven within its motor limit, feet held
    by friction; the next swing leg (R, letter L) turns its hip link down within the hub's
    plane."""
    from strider_jax.crosscheck.walk_reset import RESET_MOTORS, reset_motor_limits

    options = W.WalkOptions(tripod=TripodOptions(dt=2e-3, t_max=1.5))
    w = W.walk(make_design(**RESETTER), steps=1, options=options)
    assert w.failure == "ok" and w.steps_taken == 1, w.failure
    first = w.steps[0]
    assert np.all(first.reset_peak_torque > 0.0)
    assert np.all(first.reset_peak_torque <= reset_motor_limits(50.0, 200.0))
    assert first.reset_slip <= options.slip_tol and first.reset_hub_error < 0.01
    end = dict(zip(RESET_MOTORS, first.qpos[-1][[first.model.joint(n).qposadr[0]
                                                 for n in RESET_MOTORS]], strict=True))
    assert abs(end["abductor_R"]) > math.radians(20.0)  # its hip link turned (26.5 deg)
    rod = W.walk(make_design(**RESETTER), steps=1,
                 options=replace(options, legs="rod"))
    assert rod.failure == "reset_joint_limit"


def test_identical_legs_set_l1_from_the_legs():
    """Identical legs: a stance leg of l3 + l4 on a horizontal hip link cannot reach Table
    2's l1 = 1.87 m triangle; jointed_design sets l1 so it reaches with its knee bent."""
    from strider_jax.crosscheck.mjcf_tripod import InfeasibleStart, stance_knee, tripod_geometry

    hip, foot, out = np.zeros(3), np.array([0.2, 0.3, -1.5]), np.array([0.0, 1.0, 0.0])
    knee = stance_knee(hip, foot, out, 0.9, 0.8)
    assert np.linalg.norm(knee - hip) == pytest.approx(0.9)
    assert np.linalg.norm(foot - knee) == pytest.approx(0.8)
    assert np.dot(np.cross(foot - hip, knee - hip), np.cross(foot - hip, out)) > 0.0
    with pytest.raises(InfeasibleStart, match="cannot reach"):
        stance_knee(hip, foot, out, 0.7, 0.7)
    design = make_design(**STEPPER)
    v, q = W._start(design)
    with pytest.raises(InfeasibleStart, match="cannot reach"):
        tripod_geometry(v, q, TripodOptions(stance_legs="jointed"))
    jd = W.jointed_design(design)
    vj, qj = W._start(jd)
    g = tripod_geometry(vj, qj, TripodOptions(stance_legs="jointed"))
    l1, l2, l3, l4 = vj.length
    chord = math.sqrt(l3**2 + l4**2 + 2 * l3 * l4 * math.cos(math.radians(W.STANCE_KNEE_DEG)))
    assert np.linalg.norm(g.S[0] - g.A[0]) == pytest.approx(chord, abs=1e-6)
    assert 1.70 < l1 < 1.80 and float(jd.get("c1")) / l1 == pytest.approx(
        float(design.get("c1")) / float(design.get("l1")))


def test_settle_ends_on_three_feet_at_rest(settled):
    _, _, _, run = settled
    assert run.failure == "ok" and 0.0 < run.tip_ratio < 1.0
    sim = run.sim
    touch = [sim.data.sensordata[sim.layout.slices()[f"touch_{f}"].start] for f in
             ("SL", "SR", "F")]
    assert min(touch) > 0.0 and np.linalg.norm(sim.data.qvel[:6]) < 0.1


def test_reset_torques_within_limits(settled):
    """The reset machinery on a reachable target: the hub 3 cm back, its orientation kept;
    every hinge driven, feet held by friction, torques within the motor limits."""
    _, v, options, run = settled  # the last test to use the fixture: it moves the robot
    target = run.sim.data.qpos[:3].copy()
    target[0] -= 0.03
    W._reset(run, v, target, run.sim.data.qpos[3:7].copy(), options)
    from strider_jax.crosscheck.walk_reset import RESET_MOTORS, reset_motor_limits

    limits = reset_motor_limits(50.0, 200.0)
    assert run.failure == "ok", run.failure
    assert run.reset_peak.shape == (len(RESET_MOTORS),) and np.all(run.reset_peak > 0.0)
    assert np.all(run.reset_peak <= limits)
    assert run.slip <= options.slip_tol and run.hub_error < 0.005 and run.error < 0.02


def test_reset_to_the_next_release_fails_with_a_code(one_step):
    assert one_step.failure == "reset_joint_limit" and one_step.steps_taken == 0
    row = one_step.steps[0].to_row()
    assert row["failure"] == "reset_joint_limit" and row["step_failure"] == "ok"
    assert 0.0 < row["tip_energy_ratio"] < 1.0


def test_role_change_next_step_starts_on_the_landed_feet():
    """Ideal reset: step 2 is released from the feet where step 1 left them, with the
    roles changed by the letter L: the right rear foot swings, the left rear foot and the
    foot that landed are the new stance pair."""
    w = W.walk(make_design(**STEPPER), steps=2,
               options=W.WalkOptions(tripod=COARSE, reset="ideal", legs="rod"))
    assert len(w.steps) == 2 and w.steps[0].failure == "ok"
    first, second = w.steps
    landed = first.landing_feet  # legs L, R, S of step 1, world
    # step 2's (left stance, right stance, swing) = step 1's (L, S, R) for the letter L
    np.testing.assert_allclose(second.release_feet[0], landed[0], atol=1e-9)
    np.testing.assert_allclose(second.release_feet[1], landed[2], atol=1e-9)
    np.testing.assert_allclose(second.release_feet[2], landed[1], atol=1e-9)
    assert 40.0 < math.degrees(second.heading_change) < 80.0  # 60 deg if equilateral
    assert second.letter == "L" and second.step.stepped


def test_after_a_simulated_reset_the_next_step_starts_where_it_left_the_feet():
    """The simulated reset slides the feet (here 4.5 mm): step 2 is released from the
    feet where the reset left them (``landing_feet``, as docs/model.md says), not from the
    settled feet before it (4.6-7 mm off)."""
    w = W.walk(make_design(**RESETTER), steps=2,
               options=W.WalkOptions(tripod=TripodOptions(dt=2e-3, t_max=1.5)))
    assert [s.failure for s in w.steps] == ["ok", "ok"]
    first, second = w.steps
    assert first.reset_slip > 1e-3  # the reset did move the feet
    np.testing.assert_allclose(second.release_feet, first.landing_feet[[0, 2, 1]], atol=1e-6)


def test_settle_slip_is_the_slide_over_the_whole_settle(monkeypatch):
    """``settle_slip`` is the largest foot slide since the landing, summed over every
    settle window (it was the largest slide within one 0.05 s window: 26.6 against
    43.7 mm for design 343 at 1 ms)."""
    design = make_design(**RESETTER)
    v, q = W._start(design)
    options = W.WalkOptions(tripod=TripodOptions(dt=2e-3, t_max=1.5))
    seen = []
    velocity = W._Sim.contact_velocity

    def recorded(self):
        seen.append(velocity(self))
        return seen[-1]

    monkeypatch.setattr(W._Sim, "contact_velocity", recorded)
    run = W._run_step(design, v, W._first_triangle(v, q, options.tripod), q, options)
    assert run.failure == "ok" and len(seen) > 2 * round(W._WINDOW / 2e-3)  # windows > 1
    slide = np.cumsum(np.array(seen) * 2e-3, axis=0)
    assert run.settle_slip == pytest.approx(np.linalg.norm(slide, axis=2).max(), rel=1e-9)


def test_front_walk_columns():
    import pandas as pd

    from strider_jax.analysis.front import WALK_KEYS, pareto_front, with_walks

    paper_l3 = float(make_design().get("l3"))  # the paper's design: falls in 3D
    frame = pd.DataFrame({"design_id": [7], "l3": [paper_l3], "valid": [True], "stride": [0.5],
                          "impact_vx": [1.0], "impact_vy": [0.0], "cg_height_change": [0.01],
                          "stability_margin": [0.1]})
    front = pareto_front(frame)
    before = front.to_json()
    walked = with_walks(front, 2, options=W.WalkOptions(tripod=TripodOptions(dt=2e-3)))
    row = walked.designs.iloc[0]
    assert row["steps_taken"] == 0 and row["walk_failure"] == "fell" and not row["walks"]
    assert math.isnan(row["map_max_abs_eigenvalue"]) and row["map_failure"] == "fell"
    js = walked.to_json()
    assert set(js["designs"][0]) == set(before["designs"][0]) | set(WALK_KEYS)
    assert js["designs"][0]["map_max_abs_eigenvalue"] is None
    with pytest.raises(ValueError, match="steps = 0"):
        with_walks(front, 0)


def test_design_known_to_fall_ends_at_step_1():
    # The paper's Table 2 design tips forward onto its swing foot in 3D (tripod.py).
    w = W.walk(make_design(), steps=3,
               options=W.WalkOptions(tripod=TripodOptions(dt=2e-3, t_max=2.0)))
    assert w.failure == "fell" and w.steps_taken == 0
    assert [s.index for s in w.steps] == [1] and w.steps[0].failure == "fell"


def test_bad_input_is_an_error_or_a_failure_code(capsys):
    no_pose = W.walk(make_design(l3=0.5, l4=0.5), steps=2)
    assert no_pose.failure == "infeasible_start" and no_pose.steps_taken == 0
    assert W.step_map(make_design(l3=0.5, l4=0.5)).failure == "infeasible_start"
    with pytest.raises(ValueError, match="settle"):
        W.WalkOptions(settle=0.0)
    with pytest.raises(ValueError, match="mode"):
        W.WalkOptions(tripod=TripodOptions(mode="hold"))
    for field, value in (("reset", "free"), ("release", "knee"), ("reset_cg_margin", -0.1),
                         ("legs", "wooden")):
        with pytest.raises(ValueError, match=field):
            W.WalkOptions(**{field: value})
    with pytest.raises(ValueError, match="all_motors"):
        TripodOptions(all_motors=1)
    for field, value in (("stance_legs", "bent"), ("abductor_axis", "z")):
        with pytest.raises(ValueError, match=field):
            TripodOptions(**{field: value})
    assert main(["walk", "--path", "zigzag", "--steps", "3"]) == 2
    assert "path = 'zigzag' is invalid" in capsys.readouterr().err
    assert main(["walk", "--steps", "0"]) == 2
    assert "steps = 0 is invalid" in capsys.readouterr().err
    # flags that did nothing where given: --top without --from, an animation with --from
    assert main(["walk", "--steps", "1", "--top", "3"]) == 2
    assert "--top needs --from DIR" in capsys.readouterr().err
    assert main(["walk", "--from", ".", "--video", "w.gif"]) == 2
    assert "--video animates one design; not with --from" in capsys.readouterr().err
    assert main(["walk", "--t-max-3d", "20"]) == 2
    assert "--t-max-3d = 20.0 is invalid" in capsys.readouterr().err


def test_walk_table_in_a_sweep_spec():
    from strider_jax.sweep.spec import SpecError, parse_spec

    base = '[axes]\nl3 = { values = [0.5, 0.6] }\n'
    plain = parse_spec(base)
    spec = parse_spec(base + '[walk]\nsteps = 3\npath = "LL"\ntop = 5\nmap = true\n')
    assert plain.walk is None and spec.hash() == plain.hash()  # post-processing only
    assert (spec.walk.steps, spec.walk.path, spec.walk.top, spec.walk.map) == (3, "LL", 5, True)
    for table, words in (("steps = 0", "walk.steps"), ('steps = 3\npath = "up"', "walk.path"),
                         ('steps = 4\npath = "LR"', "need 3"), ("steps = 2\nspeed = 1", "speed")):
        with pytest.raises(SpecError, match=words):
            parse_spec(base + "[walk]\n" + table + "\n")


def test_stance_offset_moves_the_stance_feet_only():
    import mujoco

    from strider_jax.crosscheck.mjcf_tripod import tripod_model

    with pytest.raises(ValueError, match="stance_offset"):
        TripodOptions(stance_offset=1.5)
    opts = TripodOptions(stance_half_width=0.3, stance_offset=0.05)
    model = tripod_model(make_design(**STEPPER), opts)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    site = {s: data.site_xpos[model.site(s).id] for s in ("SL", "SR", "F", "H")}
    np.testing.assert_allclose([site["SL"][1], site["SR"][1]], [0.35, -0.25], atol=1e-12)
    np.testing.assert_allclose([site["F"][1], site["H"][1], site["F"][2]], 0.0, atol=1e-12)
