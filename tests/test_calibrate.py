"""Calibration: recovery of known parameters from synthetic targets, uncertainty, CLI JSON.

Uses the ``CONFIG`` and ``CHUNK`` of test_gradients.py (one shared compiled program).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from strider_jax import Config, make_design, simulate
from strider_jax.calibrate import calibrate, parse_targets, rounding_sigma
from strider_jax.cli import main
from strider_jax.refine import RefineSettings

CONFIG = Config(contact="lenient", t_max=1.0)
CHUNK = 4
TRUE = {"inertia_scale": 1.25, "shank_angle0_deg": 3.0}
FREE = tuple(TRUE)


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
    # the Jacobian column of inertia_scale against a central difference of the simulation
    h = 1e-5
    up = simulate(make_design(**{**TRUE, "inertia_scale": fit.fitted["inertia_scale"] + h,
                                 "shank_angle0_deg": fit.fitted["shank_angle0_deg"]}), CONFIG)
    dn = simulate(make_design(**{**TRUE, "inertia_scale": fit.fitted["inertia_scale"] - h,
                                 "shank_angle0_deg": fit.fitted["shank_angle0_deg"]}), CONFIG)
    fd = (float(up.result.step_time) - float(dn.result.step_time)) / (2 * h)
    assert fit.jacobian[0, 0] == pytest.approx(fd, rel=1e-5)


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
    with pytest.raises(ValueError, match="no targets"):
        calibrate({}, FREE)
    with pytest.raises(ValueError, match="sigma of target stride"):
        calibrate({"stride": 0.5}, FREE, sigma={"stride": -1.0})
