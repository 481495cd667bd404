"""Tests of the independent scalar reference model (strider_jax.reference)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from strider_jax.reference import (
    DEFAULT_PARAMS,
    METRIC_KEYS,
    ReferenceResult,
    energy,
    resolve_params,
    simulate_reference,
    spring_energy,
)

OPTIMISED = {"inertia_scale": 3.689, "shank_angle0_deg": -4.0}


@pytest.fixture(scope="module")
def default_run() -> ReferenceResult:
    return simulate_reference()


@pytest.fixture(scope="module")
def optimised_run() -> ReferenceResult:
    return simulate_reference(OPTIMISED)


def _check_quoted(metrics: dict[str, float], quoted: dict[str, str]) -> None:
    """Compare with values quoted to a number of digits (tolerance: half a last digit)."""
    for key, text in quoted.items():
        decimals = len(text.split(".")[1]) if "." in text else 0
        assert metrics[key] == pytest.approx(float(text), abs=0.5 * 10.0**-decimals), key


def test_default_design_headline_numbers(default_run: ReferenceResult) -> None:
    assert default_run.failure == "ok"
    m = default_run.metrics
    _check_quoted(
        m,
        {
            "start_lean_deg": "3.756",
            "start_spacing": "0.2669",
            "step_time": "0.6176",
            "stride": "0.4713",
            "step_speed": "0.763",
            "max_clearance": "0.1527",
            "impact_vx": "3.333",
            "impact_vy": "-1.243",
        },
    )
    assert 68.3 <= m["max_rpm_knee"] < 68.4  # quoted as "68.3" (truncated, not rounded)
    assert 0.02 < m["initial_penetration"] < 0.1


def test_default_design_regression_values(default_run: ReferenceResult) -> None:
    expected = {
        "step_time": 0.617622112556,
        "stride": 0.471310040555,
        "max_clearance": 0.152739730801,
        "impact_vx": 3.33275094818,
        "impact_vy": -1.24326813509,
        "cg_height_change": 5.18283197375e-4,
        "end_lean_deg": -0.431048922453,
        "max_rpm_stance": 3.0102189445,
        "max_rpm_rotator": 38.7917664061,
        "max_rpm_flexure": 2.70355218626,
        "max_rpm_knee": 68.3620413406,
        "max_torque_rotator": 2.67085148953,
        "max_torque_flexure": 2.00341326425,
        "initial_penetration": 0.0634610242508,
        "cost": 12.6579870635,
    }
    for key, value in expected.items():
        assert default_run.metrics[key] == pytest.approx(value, rel=1e-6), key


def test_optimised_design_headline_numbers(optimised_run: ReferenceResult) -> None:
    assert optimised_run.failure == "ok"
    _check_quoted(
        optimised_run.metrics, {"step_time": "0.7333", "stride": "0.5390", "step_speed": "0.735"}
    )


def test_result_structure_and_consistency(default_run: ReferenceResult) -> None:
    r = default_run
    m = r.metrics
    assert set(m) == set(METRIC_KEYS)
    assert all(math.isfinite(v) for v in m.values())
    n = r.t.size
    assert r.q.shape == (n, 4) and r.qd.shape == (n, 4) and r.foot.shape == (n, 2)
    assert r.t[0] == 0.0 and r.t[-1] == m["step_time"]
    assert np.allclose(np.diff(r.t[:-1]), 1e-3)
    assert r.foot[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert r.foot[-1, 1] == pytest.approx(0.0, abs=1e-9)
    assert r.foot[0, 0] == pytest.approx(-m["start_spacing"], abs=1e-12)
    assert r.foot[-1, 0] == pytest.approx(m["end_spacing"], abs=1e-12)
    assert np.allclose(r.qd[0], 0.0)
    assert r.q[0, 1] == pytest.approx(r.q[0, 2], abs=1e-14)  # pelvis, thigh collinear
    assert r.q[0, 3] == pytest.approx(0.0, abs=1e-14)
    assert math.degrees(math.pi - r.q[0, 0]) == pytest.approx(m["start_lean_deg"], abs=1e-12)
    # Whole-robot CG 1 cm ahead of the pivot at release.
    p = resolve_params(None)
    th = r.q[0]
    ax = np.stack([np.sin(th), -np.cos(th)], axis=1)
    lens = np.array([p[f"l{i}"] for i in range(1, 5)])
    cs = np.array([p[f"c{i}"] for i in range(1, 5)])
    ms = np.array([p[f"m{i}"] for i in range(1, 5)])
    joints = np.vstack([[0.0, 0.0], np.cumsum(lens[:, None] * ax, axis=0)[:-1]])
    x_cg = np.sum(ms * (joints[:, 0] + cs * ax[:, 0])) / ms.sum()
    assert x_cg == pytest.approx(0.01, abs=1e-12)
    # Refined maxima are never below, and close to, the sampled values.
    assert m["max_clearance"] >= r.foot[:, 1].max()
    assert m["max_clearance"] - r.foot[:, 1].max() < 1e-5
    knee = np.abs(r.qd[:, 3] - r.qd[:, 2]) * 60 / (2 * np.pi)
    assert m["max_rpm_knee"] >= knee.max() and m["max_rpm_knee"] - knee.max() < 1e-2
    assert m["initial_penetration"] >= -r.foot[r.t < 0.3, 1].min()
    cost = (
        (m["end_ratio"] - m["start_ratio"]) ** 2
        + m["impact_vx"] ** 2
        + m["impact_vy"] ** 2
        + m["cg_height_change"] ** 2
        + (m["stride"] - 2 * m["start_spacing"]) ** 2
    )
    assert m["cost"] == pytest.approx(cost, rel=1e-12)


def _numpy_energy(p: dict, th: np.ndarray, om: np.ndarray) -> np.ndarray:
    """Independent T + V from link kinematics (absolute angles (N, 4))."""
    lens = np.array([p[f"l{i}"] for i in range(1, 5)])
    cs = np.array([p[f"c{i}"] for i in range(1, 5)])
    ms = np.array([p[f"m{i}"] for i in range(1, 5)])
    inertias = np.array([p[f"I{i}"] for i in range(1, 5)])
    total = np.zeros(th.shape[0])
    joint_v = np.zeros((th.shape[0], 2))
    joint_y = np.zeros(th.shape[0])
    for i in range(4):
        tangent = np.stack([np.cos(th[:, i]), np.sin(th[:, i])], axis=1) * om[:, i : i + 1]
        v_cg = joint_v + cs[i] * tangent
        y_cg = joint_y - cs[i] * np.cos(th[:, i])
        total += 0.5 * ms[i] * np.sum(v_cg**2, axis=1) + 0.5 * inertias[i] * om[:, i] ** 2
        total += ms[i] * p["g"] * y_cg
        joint_v = joint_v + lens[i] * tangent
        joint_y = joint_y - lens[i] * np.cos(th[:, i])
    return total


def test_energy_matches_independent_formula() -> None:
    rng = np.random.default_rng(0)
    params = {"I3": 0.07, "inertia_scale": 2.0, "g": 9.7}
    p = resolve_params(params)
    th = rng.uniform(-np.pi, np.pi, (20, 4))
    om = rng.normal(0.0, 3.0, (20, 4))
    assert np.allclose(energy(params, th, om), _numpy_energy(p, th, om), rtol=1e-12, atol=1e-12)
    assert isinstance(energy(params, th[0], om[0]), float)


def test_energy_conserved_passive() -> None:
    params = {"k": 0.0, "kp": 0.0, "kd": 0.0, "t_max": 1.0}
    r = simulate_reference(params)
    assert r.t[-1] > 0.4
    e = energy(params, r.q, r.qd)
    kinetic_scale = np.max(e) - np.min(energy(params, r.q, np.zeros_like(r.qd)))
    assert np.max(np.abs(e - e[0])) <= 1e-8 * abs(e[0])
    assert np.max(np.abs(e - e[0])) <= 1e-8 * kinetic_scale


def test_energy_plus_spring_conserved_with_flexure_spring() -> None:
    params = {"k": 0.0, "kp": 200.0, "kd": 0.0, "t_max": 1.0}
    r = simulate_reference(params)
    assert r.t[-1] > 0.4
    e = energy(params, r.q, r.qd) + spring_energy(params, r.q)
    assert np.max(np.abs(e - e[0])) <= 1e-8 * abs(e[0])
    assert np.max(np.abs(spring_energy(params, r.q))) > 1e-6  # the spring does work


def test_rk4_matches_dop853(default_run: ReferenceResult) -> None:
    r = simulate_reference(integrator="rk4", dt=1e-3)
    assert r.failure == "ok"
    for key in ("step_time", "stride", "max_clearance", "impact_vx", "impact_vy"):
        assert r.metrics[key] == pytest.approx(default_run.metrics[key], rel=1e-6), key
    assert r.t[-1] == r.metrics["step_time"]


def test_zoh_is_first_order(default_run: ReferenceResult) -> None:
    ref = default_run.metrics["step_time"]
    diffs = []
    for dt in (1e-3, 5e-4):
        r = simulate_reference(integrator="rk4", dt=dt, control_hold="zoh")
        assert r.failure == "ok"
        diffs.append(r.metrics["step_time"] - ref)
    assert 0 < abs(diffs[0]) < 1e-3
    assert 1.7 < diffs[0] / diffs[1] < 2.3


def test_strict_contact() -> None:
    assert simulate_reference({"l4": 0.9, "contact": "strict"}).failure in (
        "immediate_contact",
        "infeasible_start",
    )
    r = simulate_reference({"contact": "strict"})  # the release dip touches the ground
    assert r.failure == "immediate_contact"
    assert r.metrics["cost"] == 100.0


@pytest.mark.parametrize(
    ("params", "expected"),
    [
        ({"t_max": 0.1}, "no_touchdown"),
        ({"k": -20.0}, "fell"),
        ({"k": 0.0}, "landed_behind"),
        ({"l4": 0.9}, "infeasible_start"),
    ],
)
def test_failures_are_penalised(params: dict, expected: str) -> None:
    r = simulate_reference(params)
    assert r.failure == expected
    assert r.metrics["cost"] == 100.0
    terms = ("cost_ratio", "cost_velocity", "cost_cg", "cost_stride")
    assert all(math.isfinite(r.metrics[key]) for key in terms)
    if expected == "landed_behind":
        assert r.metrics["end_spacing"] <= 0.0 and r.metrics["cost_velocity"] > 0.0


@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("l1", -1.0),
        ("l3", 0.0),
        ("c2", 0.5),
        ("c4", -0.1),
        ("m3", 0.0),
        ("I2", -0.1),
        ("inertia_scale", 0.0),
        ("t_max", 0.0),
        ("kp", float("nan")),
        ("k", float("inf")),
        ("tau_max_rotator", 0.0),
        ("g", "9.81"),
        ("contact", "sticky"),
    ],
)
def test_invalid_params_raise(key: str, value: object) -> None:
    with pytest.raises(ValueError, match=key):
        simulate_reference({key: value})


def test_unknown_key_and_options_raise() -> None:
    with pytest.raises(ValueError, match="not_a_param"):
        simulate_reference({"not_a_param": 1.0})
    with pytest.raises(ValueError, match="integrator"):
        simulate_reference(integrator="euler")
    with pytest.raises(ValueError, match="control_hold"):
        simulate_reference(integrator="rk4", control_hold="foh")
    assert set(resolve_params(None)) == set(DEFAULT_PARAMS)


# --------------------------------------------------------------------------- liftoff contact


@pytest.fixture(scope="module")
def liftoff_run() -> ReferenceResult:
    return simulate_reference({"contact": "liftoff"})


def test_liftoff_table2_steps_late(liftoff_run: ReferenceResult) -> None:
    """With its foot held by the ground (mu = 0.8) Table 2 sticks while it tips forward,
    lifts where it can no longer stick (1.0755 s), and lands with the stance past 50 deg."""
    r = liftoff_run
    assert r.failure == "ok"
    m = r.metrics
    assert m["liftoff_time"] == pytest.approx(1.075455, abs=2e-6)
    assert m["slide_distance"] == 0.0 and m["initial_penetration"] < 1e-9
    assert m["step_time"] == pytest.approx(1.530245, abs=1e-5)
    assert m["end_lean_deg"] > 50.0
    held = r.t <= m["liftoff_time"]
    assert np.abs(r.foot[held, 1]).max() < 1e-9  # held on the ground
    assert np.abs(r.foot[held, 0] - r.foot[0, 0]).max() < 1e-9  # and at rest
    assert r.foot[:, 1].min() >= -1e-9


def test_liftoff_painleve_at_the_slip_point(liftoff_run: ReferenceResult) -> None:
    """Just before Table 2's foot can no longer stick, sliding backward has a negative
    denominator (Painleve) and the free foot accelerates upward: it is released to fly."""
    from strider_jax.reference.contact import release_phase
    from strider_jax.reference.model import Model as _Model

    r = liftoff_run
    k = int(np.searchsorted(r.t, r.metrics["liftoff_time"])) - 1
    model = _Model(resolve_params({"contact": "liftoff"}))
    y = np.concatenate([np.diff(r.q[k], prepend=0.0), np.diff(r.qd[k], prepend=0.0)])
    anchor = model.foot_x(y)
    stick = model.contact(y, "stick", anchor)
    assert 0.0 < abs(stick.force[0]) < 0.8 * stick.force[1]
    assert model.contact(y, "slide_backward", anchor).slide_denominator < 0.0
    assert model.contact(y, "slide_forward", anchor).slide_denominator > 0.0
    assert stick.normal_residual < 0.0 and release_phase(stick, "slide_backward") == "free"


def test_liftoff_on_a_frictionless_floor_steps() -> None:
    r = simulate_reference({"contact": "liftoff", "mu": 0.0})
    assert r.failure == "ok"
    m = r.metrics
    assert m["liftoff_time"] == pytest.approx(0.4354, abs=1e-4)
    assert m["slide_distance"] == pytest.approx(0.1557, abs=1e-4)
    assert m["initial_penetration"] < 1e-9
    assert r.foot[:, 1].min() >= -1e-9  # never below the ground
    lifted = r.t > m["liftoff_time"]
    assert r.foot[~lifted, 1].max() < 1e-9 and m["max_clearance"] > 0.3


def test_reference_lenient_reports_no_contact(default_run: ReferenceResult) -> None:
    assert default_run.metrics["liftoff_time"] == 0.0
    assert default_run.metrics["slide_distance"] == 0.0


def test_reference_foot_kinematics() -> None:
    """The contact's sympy Jacobian maps rates to the foot velocity of ``equations``, and its
    velocity-product term is the time derivative of ``J u`` along a motion."""
    from strider_jax.reference.contact import foot_kinematics_functions
    from strider_jax.reference.equations import foot_velocity, relative_to_absolute

    p = resolve_params({"l3": 0.8, "l4": 1.1})
    lengths = [p[f"l{i}"] for i in range(1, 5)]
    fn = foot_kinematics_functions()
    rng = np.random.default_rng(3)
    q, u, a = rng.uniform(-2, 2, 4), rng.normal(size=4), rng.normal(size=4)
    _, jac, jdot_u = fn(*q, *u, *lengths)
    jac = np.asarray(jac, dtype=float)
    expected = foot_velocity(p, relative_to_absolute(q), relative_to_absolute(u))
    np.testing.assert_allclose(jac @ u, expected, rtol=1e-12, atol=1e-12)
    # d/dt (J(q) u) with q' = u, u' = a, by central differences in time
    h = 1e-6
    jp = np.asarray(fn(*(q + h * u), *(u + h * a), *lengths)[1], dtype=float)
    jm = np.asarray(fn(*(q - h * u), *(u - h * a), *lengths)[1], dtype=float)
    numeric = (jp @ (u + h * a) - jm @ (u - h * a)) / (2 * h)
    np.testing.assert_allclose(jac @ a + np.ravel(jdot_u), numeric, rtol=1e-7, atol=1e-7)


def test_liftoff_options_and_mu_are_checked() -> None:
    with pytest.raises(ValueError, match="contact"):
        simulate_reference({"contact": "liftoff"}, integrator="rk4")
    with pytest.raises(ValueError, match="mu"):
        simulate_reference({"contact": "liftoff", "mu": -0.1})


def test_a_release_pose_with_the_swing_foot_ahead_of_the_pin_is_infeasible() -> None:
    """A shank angle of 15 deg puts the released swing foot ahead of ``O``: no release
    pose in either model (the JAX one simulated it: ``landed_behind``, and at 12 deg with
    ``k = 10`` an ``ok`` step of cost 8.98 where the reference says ``infeasible_start``);
    the optimised design's -4 deg is a pose in both."""
    from strider_jax import Config, Failure, make_design, simulate

    for params, expected in (({"shank_angle0_deg": 15.0}, "infeasible_start"),
                             ({"shank_angle0_deg": 12.0, "k": 10.0}, "infeasible_start"),
                             (OPTIMISED, "ok")):
        assert simulate_reference({**params, "contact": "lenient"}).failure == expected
        jax_failure = simulate(make_design(**params), Config(contact="lenient")).result.failure
        assert Failure(int(jax_failure)).label == expected, params
    # margin_release measures the rule: the foot's distance behind O, through zero between
    # 11 and 11.5 deg (it was a flat -1e-9 beyond, no direction back for a refinement)
    for angle in (11.0, 11.5, 12.0):
        r = simulate(make_design(shank_angle0_deg=angle), Config(contact="lenient")).result
        ref = simulate_reference({"shank_angle0_deg": angle, "contact": "lenient"})
        margin = float(r.margin_release)
        assert margin == pytest.approx(ref.metrics["margin_release"], abs=1e-9)
        assert margin == pytest.approx(float(r.start_spacing), abs=1e-9)
        assert (margin > 0) == (angle < 11.2)


@pytest.mark.parametrize("engine", ["xla", "kernel"])
def test_t_max_between_two_steps_ends_the_window_there(engine: str) -> None:
    """The default lenient step touches down at 0.61762 s. At ``t_max = 0.6175`` (not a
    whole number of 1 ms steps) it is ``no_touchdown`` as in the reference (the free modes
    ran 618 steps: ``ok``); at ``dt = 4 ms``, ``t_max = 0.6178`` it is ``ok`` as in the
    reference (154 steps ended at 0.616 s: ``no_touchdown``)."""
    from strider_jax import Config, Failure, make_design, simulate

    for settings, expected in (({"t_max": 0.6175}, "no_touchdown"),
                               ({"t_max": 0.6178, "dt": 0.004}, "ok")):
        reference = simulate_reference({"t_max": settings["t_max"], "contact": "lenient"})
        assert reference.failure == expected
        config = Config(contact="lenient", engine=engine, precision="f64", **settings)
        got = simulate(make_design(), config).result.failure
        assert Failure(int(got)).label == expected, settings
    # a whole number of small steps in fp32: the step time is a sum of 10294 rounded steps,
    # 1e-4 s off, and the step that ends at t_max is no late one
    f32 = Config(contact="lenient", engine=engine, precision="f32", dt=6e-5, t_max=0.61764)
    assert Failure(int(simulate(make_design(dtype=np.float32), f32).result.failure)) is (
        Failure.OK)
