"""Calibration: recovery of known parameters from synthetic targets, uncertainty, CLI JSON,
under the paper-compatible contact (``lenient``) and the default lift-off contact.

The lenient tests use ``CONFIG`` and ``CHUNK``, the lift-off ones ``LIFTOFF`` and
``LIFTOFF_CHUNK``: the fits' forward-mode programs (the starts' gradients, and the rows of
one design's F, targets and margins with their Jacobian) are shared by the fit, its
Jacobian and the CLI call of each contact mode. The derivatives are held to central
differences (the Jacobian of each mode, the KKT point of the constrained fit).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from strider_jax import Config, make_design, simulate
from strider_jax.analysis.calibrate import (
    LIFTOFF_BOUNDS,
    calibrate,
    inertia_ratios,
    parse_targets,
    rounding_sigma,
)
from strider_jax.cli import main
from strider_jax.core.design import stack_designs
from strider_jax.core.names import MARGIN_NAMES
from strider_jax.refine import RefineSettings

CONFIG = Config(contact="lenient", t_max=1.0)
CHUNK = 4
TRUE = {"inertia_scale": 1.25, "shank_angle0_deg": 3.0}
FREE = tuple(TRUE)

FD_STEPS = {"inertia_scale": 1e-5, "shank_angle0_deg": 1e-4}
"""Central-difference steps of the free parameters (FREE's order)."""

LIFTOFF = Config(contact="liftoff", t_max=1.0)
LIFTOFF_CHUNK = 2
# a valid lift-off step (trailing shank); the fit starts from another one (1.0, -14 deg)
LIFTOFF_TRUE = {"inertia_scale": 1.5, "shank_angle0_deg": -16.0}
LIFTOFF_START = {"shank_angle0_deg": -14.0}


def _at_neighbours(fitted: dict, config: Config, metrics) -> dict[str, np.ndarray]:
    """The ``metrics`` at ``fitted`` +- FD_STEPS along each free parameter, (P, 2) each
    (+h, -h), from one batch on the XLA engine; every neighbour an ok step."""
    assert tuple(FD_STEPS) == FREE  # the Jacobian's column order
    rows = [make_design(**{**fitted, name: fitted[name] + sign * h})
            for name, h in FD_STEPS.items() for sign in (1.0, -1.0)]
    result = simulate(stack_designs(rows), config.replace(engine="xla")).result
    assert np.all(np.asarray(result.failure) == 0)
    return {n: np.asarray(getattr(result, n)).reshape(len(FD_STEPS), 2) for n in metrics}


def _central_difference(values: np.ndarray) -> np.ndarray:
    """d/dtheta_j, (P,), from values at the neighbours of :func:`_at_neighbours`."""
    return (values[:, 0] - values[:, 1]) / (2 * np.array(list(FD_STEPS.values())))


@pytest.fixture(scope="module")
def synthetic():
    """Targets simulated at TRUE; the fit starts from the paper's design (1.0, 0 deg)."""
    result = simulate(make_design(**TRUE), CONFIG).result
    targets = {"step_time": float(result.step_time), "stride": float(result.stride)}
    sigma = {"step_time": 1e-4, "stride": 1e-4}
    fit = calibrate(targets, FREE, make_design(), sigma=sigma, config=CONFIG,
                    settings=RefineSettings(steps=25, gtol=1e-10, ftol=1e-14, chunk=CHUNK),
                    starts=2)
    return targets, sigma, fit


def test_recovers_known_parameters(synthetic):
    targets, _, fit = synthetic
    assert fit.failure == "ok"
    for name, value in TRUE.items():
        assert fit.fitted[name] == pytest.approx(value, rel=1e-4, abs=1e-4), name
    for name, value in targets.items():
        assert fit.achieved[name] == pytest.approx(value, abs=1e-7), name
    assert fit.chi2 < 1e-3 and fit.dof == 0
    assert fit.at_bound == ()


def test_uncertainty_from_the_jacobian(synthetic):
    _, sigma, fit = synthetic
    assert fit.jacobian.shape == (2, 2)
    assert np.all(np.isfinite(fit.jacobian))
    # two targets, two parameters: Cov = J^-1 diag(sigma^2) J^-T exactly
    j_inv = np.linalg.inv(fit.jacobian)
    cov = j_inv @ np.diag([sigma["step_time"] ** 2, sigma["stride"] ** 2]) @ j_inv.T
    np.testing.assert_allclose(fit.covariance, cov, rtol=1e-8)
    for k, name in enumerate(FREE):
        assert fit.stderr[name] == pytest.approx(np.sqrt(cov[k, k]), rel=1e-8)
    # the whole Jacobian (forward mode) against central differences of the simulation
    at = _at_neighbours(fit.fitted, CONFIG, ("step_time", "stride"))
    for k, metric in enumerate(("step_time", "stride")):
        assert fit.jacobian[k] == pytest.approx(_central_difference(at[metric]), rel=1e-5), metric


def test_json_keys_from_the_cli(capsys):
    code = main(["calibrate", "--target", "step_time=0.62", "--target", "stride=0.47",
                 "--free", "inertia_scale", "--starts", "1", "--steps", "3",
                 "--chunk", str(CHUNK), "--set", "t_max=1.0", "--set", "contact=lenient",
                 "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert {"fitted", "targets", "achieved", "stderr", "failure"} <= set(out)
    assert set(out["fitted"]) == {"inertia_scale"} and out["failure"] == "ok"
    assert out["targets"] == {"step_time": 0.62, "stride": 0.47}
    assert out["dof"] == 1
    # the paper-compatible step is ok but not valid: its foot dips ~6 cm below the floor
    assert out["contact"] == "lenient"
    assert set(out["margins"]) == set(MARGIN_NAMES)
    assert out["margins"]["margin_floor"] < -0.01
    assert out["valid"] is False and out["physical"] is False
    # the settings that repeat the fit (review of 2026-12-25)
    assert out["config"]["t_max"] == 1.0 and out["config"]["precision"] == "f64"
    assert out["config"]["dt"] > 0 and out["seed"] == 0


def test_rounding_sigma_and_target_parsing():
    assert rounding_sigma("0.733") == pytest.approx(5e-4)
    assert rounding_sigma("2") == pytest.approx(0.5)
    assert rounding_sigma("1.5e-3") == pytest.approx(5e-5)
    assert rounding_sigma(0.539) == pytest.approx(5e-4)
    targets, sigma = parse_targets(["step_time=0.733", "stride=0.539"])
    assert targets == {"step_time": 0.733, "stride": 0.539}
    assert sigma["stride"] == pytest.approx(5e-4)
    with pytest.raises(ValueError, match="unknown metric 'speed'"):
        parse_targets(["speed=1"])
    with pytest.raises(ValueError, match="expected METRIC=VALUE"):
        parse_targets(["step_time"])
    with pytest.raises(ValueError, match="not a number"):
        parse_targets(["step_time=fast"])
    with pytest.raises(ValueError, match=r"step_time = -1 is impossible; allowed: > 0"):
        parse_targets(["step_time=-1"])  # refused before the fit compiles (review 2026-12-25)
    with pytest.raises(ValueError, match=r"max_rpm_knee = -0.5 is impossible; allowed: >= 0"):
        parse_targets(["max_rpm_knee=-0.5"])
    assert parse_targets(["stride=-0.2"])[0] == {"stride": -0.2}  # a step backwards is one
    with pytest.raises(ValueError, match="no targets"):
        calibrate({}, FREE)
    with pytest.raises(ValueError, match="sigma of target stride"):
        calibrate({"stride": 0.5}, FREE, sigma={"stride": -1.0})
    with pytest.raises(ValueError, match=re.escape("allowed: auto|forward|reverse")):
        RefineSettings(derivatives="sideways")
    with pytest.raises(ValueError, match="derivatives = 'reverse' is invalid for a calib"):
        calibrate({"stride": 0.5}, FREE, settings=RefineSettings(derivatives="reverse"))


def test_inertia_ratios_against_the_end_mass_bound():
    """I / (m c (l - c)) is s l^2 / (12 c (l - c)) for rods; 1 at the largest reachable s."""
    design = make_design(inertia_scale=1.5)
    ratio = inertia_ratios(design)
    length, cg = np.asarray(design.length), np.asarray(design.cg)
    s_max = 12.0 * cg * (length - cg) / length**2
    np.testing.assert_allclose([ratio[f"I{i + 1}"] for i in range(4)], 1.5 / s_max, rtol=1e-12)
    # the thigh (c3 = 0.1 of l3 = 0.5) binds: s = 1.92 puts its whole mass at its two ends
    assert np.argmin(s_max) == 2 and s_max[2] == pytest.approx(1.92)
    at_limit = inertia_ratios(make_design(inertia_scale=float(s_max[2])))
    assert at_limit["I3"] == pytest.approx(1.0) and max(at_limit.values()) == at_limit["I3"]
    given = inertia_ratios(make_design(I4=1.30 * 0.42 * 0.88))  # m4 c4 (l4 - c4)
    assert given["I4"] == pytest.approx(1.0)


@pytest.fixture(scope="module")
def liftoff_fit():
    """Targets simulated at LIFTOFF_TRUE under lift-off contact; fit from LIFTOFF_START."""
    result = simulate(make_design(**LIFTOFF_TRUE), LIFTOFF).result
    assert bool(result.valid)
    targets = {"step_time": float(result.step_time), "stride": float(result.stride)}
    sigma = {"step_time": 1e-4, "stride": 1e-4}
    fit = calibrate(targets, FREE, make_design(**LIFTOFF_START), sigma=sigma, config=LIFTOFF,
                    settings=RefineSettings(steps=25, gtol=1e-10, ftol=1e-14,
                                            chunk=LIFTOFF_CHUNK),
                    starts=1)
    return targets, fit


@pytest.mark.slow
def test_liftoff_recovers_known_parameters(liftoff_fit):
    targets, fit = liftoff_fit
    assert fit.contact == "liftoff" and fit.failure == "ok"
    lo, hi = LIFTOFF_BOUNDS["shank_angle0_deg"]
    assert fit.box.low[1] == lo and fit.box.high[1] == hi
    for name, value in LIFTOFF_TRUE.items():
        assert fit.fitted[name] == pytest.approx(value, rel=1e-4, abs=1e-4), name
    for name, value in targets.items():
        assert fit.achieved[name] == pytest.approx(value, abs=1e-7), name
    assert fit.chi2 < 1e-3 and fit.at_bound == ()
    # the recovered design is a valid step with reachable inertias: a physical fit
    assert fit.valid and all(fit.margins[n] > 0.0 for n in MARGIN_NAMES)
    assert fit.inertia_physical and fit.within_sigma and fit.physical
    assert fit.solutions[0]["valid"] is True


@pytest.mark.slow
def test_liftoff_jacobian_matches_central_differences(liftoff_fit):
    """dm_k/dtheta_j by forward mode through the lift-off step against central differences."""
    _, fit = liftoff_fit
    assert fit.jacobian.shape == (2, 2) and np.all(np.isfinite(fit.jacobian))
    at = _at_neighbours(fit.fitted, LIFTOFF, ("step_time", "stride"))
    for k, metric in enumerate(("step_time", "stride")):
        assert fit.jacobian[k] == pytest.approx(_central_difference(at[metric]), rel=1e-4), metric


@pytest.mark.slow
def test_liftoff_json_reports_validity(capsys, liftoff_fit):
    """The CLI under the default contact reports validity, margins and the physical verdict."""
    targets, _ = liftoff_fit
    code = main(["calibrate", "--target", f"step_time={targets['step_time']:.4f}",
                 "--target", f"stride={targets['stride']:.4f}",
                 "--free", "inertia_scale,shank_angle0_deg", "--starts", "1", "--steps", "2",
                 "--chunk", str(LIFTOFF_CHUNK), "--set", "t_max=1.0",
                 "--set", "shank_angle0_deg=-14", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["contact"] == "liftoff" and out["failure"] == "ok"
    assert set(out["margins"]) == set(MARGIN_NAMES)
    assert out["valid"] == all(v > 0.0 for v in out["margins"].values())
    assert out["bounds"]["shank_angle0_deg"] == list(LIFTOFF_BOUNDS["shank_angle0_deg"])
    ratio = out["inertia_ratio"]
    assert out["inertia_physical"] == all(0.0 < r <= 1.0 for r in ratio.values())
    within = all(abs(out["residuals"][n]) <= out["sigma"][n] for n in out["targets"])
    assert out["within_sigma"] == within
    assert out["physical"] == (out["valid"] and within and out["inertia_physical"])


@pytest.mark.slow
def test_liftoff_constrained_fit_is_valid_and_stationary():
    """Targets of an ok but invalid step (it ends leaning past max_end_lean_deg): with
    require_valid the fit is a valid step on the boundary of the valid region, where the
    gradient of F is a non-negative combination of the active margins' gradients (KKT, by
    central differences)."""
    truth = {"inertia_scale": 1.0, "shank_angle0_deg": -12.0}
    result = simulate(make_design(**truth), LIFTOFF).result
    assert int(result.failure) == 0 and not bool(result.valid)
    targets = {"step_time": float(result.step_time), "stride": float(result.stride)}
    sigma = {"step_time": 1e-3, "stride": 1e-3}
    fit = calibrate(targets, FREE, make_design(**LIFTOFF_START), sigma=sigma, config=LIFTOFF,
                    settings=RefineSettings(steps=30, chunk=LIFTOFF_CHUNK), starts=1,
                    require_valid=True)
    info = fit.constrained
    assert info is not None and info["start_valid"] and info["success"], info
    assert fit.valid and fit.failure == "ok"
    assert all(fit.margins[n] > 0.0 for n in MARGIN_NAMES)
    active = info["active_margins"]
    assert active and all(fit.margins[n] <= 1e-5 for n in active)
    assert fit.chi2 > 1.0  # the truth is outside the valid region
    # KKT at the fit, from central differences of F and the active margins (independent
    # of the fit's forward-mode derivatives)
    m = _at_neighbours(fit.fitted, LIFTOFF, (*targets, *active))
    f = 0.5 * sum(((m[n] - targets[n]) / sigma[n]) ** 2 for n in targets)
    grads = np.stack([_central_difference(v) for v in (f, *(m[n] for n in active))])
    g_f, g_active = grads[0], grads[1:]
    lam, *_ = np.linalg.lstsq(g_active.T, g_f, rcond=None)
    assert np.all(lam > 0.0), lam
    assert np.linalg.norm(g_f - g_active.T @ lam) <= 1e-3 * np.linalg.norm(g_f)
