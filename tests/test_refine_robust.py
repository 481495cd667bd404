"""Robust refinement with the margins as constraints (strider_jax.refine.robust, issue 15).

Every test uses the same problem (free shank_angle0_deg and k over Table 2, S = 2 copies,
two starts, t_max = 1 s), so one compiled value-and-gradient program serves them all.
Table 2 steps upright under lift-off contact only for a trailing shank in about
-16.25 .. -13.75 deg (docs/liftoff.md, section 3): -10 deg steps, but lands leaning more
than 10 deg (invalid); -14.5 deg is valid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from strider_jax.core.config import Config
from strider_jax.core.design import make_design, stack_designs
from strider_jax.refine import constrained
from strider_jax.refine.robust import (
    RobustSettings,
    cached_problem,
    constraint_offsets,
    derivative_config,
    problem_key,
    refine_robust,
    robust_box,
    robust_refinement_table,
    validity_slack,
)
from strider_jax.robust.tolerances import Tolerances

NAMES = ("shank_angle0_deg", "k")
CONFIG = Config(t_max=1.0)
SETTINGS = RobustSettings(samples=2, solver=constrained.ALSettings(tol=1e-4, max_evals=30,
                                                                  derivatives="forward"))
TOL = Tolerances()

# one reverse-mode compilation of the lift-off model over S + 1 copies: ~1-2 min on two idle
# cores (6-7 min measured on the shared, loaded 2-core CPU)
pytestmark = pytest.mark.slow


def _starts(*shanks: float):
    return stack_designs([make_design({"shank_angle0_deg": s}) for s in shanks])


@pytest.fixture(scope="module")
def refined():
    return refine_robust(_starts(-10.0, -14.5), NAMES, config=CONFIG, tolerances=TOL,
                         settings=SETTINGS)


def test_a_start_outside_the_valid_region_is_refined_into_it(refined):
    table = robust_refinement_table(refined)
    assert not table["start_valid"][0], "the -10 deg start must be invalid"
    assert table["valid"][0], table.iloc[0].to_dict()
    assert table["final_robust_cost"][0] < table["start_robust_cost"][0]
    assert table["final_margin_upright"][0] > 0.0
    assert table["final_shank_angle0_deg"][0] < -12.0  # a trailing shank, as the study found
    assert set(table["stop"]) <= {"kkt", "budget"}
    assert np.all(table["evaluations"] <= SETTINGS.solver.max_evals)


def test_best_is_valid_when_a_valid_start_exists(refined):
    table = robust_refinement_table(refined)
    assert table["start_valid"][1]
    best = refined.best
    assert best is not None and table["best"][best]
    assert table["valid"][best]
    # every valid start stays valid
    assert np.all(table["valid"][table["start_valid"]])
    # best: the lowest robust cost among valid final designs
    valid_costs = table["final_robust_cost"][table["valid"]]
    assert table["final_robust_cost"][best] == valid_costs.min()


def test_a_final_design_from_a_feasible_point_is_valid_in_every_copy(refined):
    """The best-point test uses the constraints without their safety offset: a returned
    feasible point has a valid nominal step and p_valid = 1 over the same copies."""
    table = robust_refinement_table(refined)
    feasible = table["source"] == "feasible"
    assert feasible.any()
    assert np.all(table["valid"][feasible])
    np.testing.assert_array_equal(table["final_p_valid"][feasible], 1.0)


def test_validity_slack_is_the_margin_offset_without_margin_floor():
    from strider_jax.core.names import MARGIN_NAMES

    slack = validity_slack(SETTINGS)
    assert slack.shape == (7 * (SETTINGS.samples + 1) + 4,)
    per = slack[:7].tolist()
    for name, value in zip(MARGIN_NAMES, per, strict=True):
        expected = 0.0 if name == "margin_floor" else SETTINGS.margin_offset - 1e-9
        assert value == pytest.approx(expected, abs=1e-15), name
    np.testing.assert_array_equal(slack[-4:], 0.0)
    np.testing.assert_array_equal(slack[:-4].reshape(SETTINGS.samples + 1, 7),
                                  np.tile(per, (SETTINGS.samples + 1, 1)))


@pytest.mark.parametrize("shank", [-13.8, -13.7, -16.2])
def test_gradient_of_the_constrained_objective_matches_central_differences(shank):
    """grad_u of the augmented Lagrangian of the robust problem, next to the upright
    boundary (-13.75 deg) and the lower edge of the stepping range (-16.25 deg)."""
    box = robust_box(NAMES)
    fun = cached_problem(box, TOL, derivative_config(CONFIG, "forward"), problem_key(SETTINGS))
    evaluate = constrained.compiled_evaluate(fun, "forward")
    base = _starts(shank, shank).astype(jnp.float64)  # as refine_robust casts its starts
    u = np.clip(box.to_unit(box.values(base)), 0.0, 1.0)
    m = jax.eval_shape(fun, jnp.asarray(u[0]), _row(base))[1].shape[0]
    lam, rho = jnp.ones((2, m)), jnp.full((2,), 10.0)
    _, grad, _, c, _, _ = evaluate(jnp.asarray(u), base, lam, rho)
    assert np.all(np.isfinite(np.asarray(grad)))
    assert np.min(np.abs(np.asarray(c[0]))) < 2.0, "the point must be near a boundary"
    h = 1e-6
    fd = []
    for j in range(box.size):
        e = np.zeros(box.size)
        e[j] = h
        value = evaluate(jnp.asarray(np.stack([u[0] + e, u[0] - e])), base, lam, rho)[0]
        fd.append((float(value[0]) - float(value[1])) / (2 * h))
    np.testing.assert_allclose(np.asarray(grad[0]), fd, rtol=2e-3, atol=1e-3 * np.max(
        np.abs(fd)))


def test_the_constraints_are_every_copys_scaled_margins_less_the_offsets_then_the_cgs():
    """``c + constraint_offsets`` of the robust problem (the program refine_robust runs) is
    the nominal design's and then each copy's margins / MARGIN_SCALES, in MARGIN_NAMES
    order, as evaluate_robust finds them with the same draws, then ``(l_i - c_i) / 0.01``."""
    from strider_jax.core.names import MARGIN_NAMES
    from strider_jax.robust.objective import MARGIN_SCALES, evaluate_robust

    box = robust_box(NAMES)
    fun = cached_problem(box, TOL, derivative_config(CONFIG, "forward"), problem_key(SETTINGS))
    evaluate = constrained.compiled_evaluate(fun, "forward")
    base = _starts(-14.5, -10.0).astype(jnp.float64)
    u = np.clip(box.to_unit(box.values(base)), 0.0, 1.0)
    m = jax.eval_shape(fun, jnp.asarray(u[0]), _row(base))[1].shape[0]
    assert m == 7 * (SETTINGS.samples + 1) + 4
    c = np.asarray(evaluate(jnp.asarray(u), base, jnp.ones((2, m)), jnp.full((2,), 10.0))[3])
    g = c + constraint_offsets(SETTINGS)
    res = evaluate_robust(base, TOL, SETTINGS.samples, SETTINGS.seed, config=CONFIG)
    for i in range(2):
        rows = g[i, :-4].reshape(SETTINGS.samples + 1, len(MARGIN_NAMES))
        for j, name in enumerate(MARGIN_NAMES):
            expected = np.concatenate([np.asarray(getattr(res.nominal, name))[i:i + 1],
                                       np.asarray(getattr(res.copies, name))[i]])
            np.testing.assert_allclose(rows[:, j], expected / MARGIN_SCALES[name],
                                       rtol=1e-9, atol=1e-9, err_msg=name)
        cg = (np.asarray(base.length)[i] - np.asarray(base.cg)[i]) / 0.01
        np.testing.assert_allclose(g[i, -4:], cg, rtol=1e-12)


def _row(design):
    return jax.tree.map(lambda x: x[0], design)


def test_cli_constrained_json_keeps_the_cost_keys_and_adds_robustness(tmp_path, capsys):
    """``strider refine --method constrained --from DIR --json`` on the same problem (so the
    compiled program is shared): the cost method's keys, plus validity, robustness, margins,
    the full design with its release pose, and the stop reason."""
    import json

    import pandas as pd

    from strider_jax.cli import main
    from strider_jax.core.design import PARAM_NAMES, design_to_columns

    cols = design_to_columns(_starts(-10.0, -14.5))
    frame = pd.DataFrame({k: np.asarray(cols[k]) for k in PARAM_NAMES})
    frame["design_id"] = [3, 4]
    frame["robust_cost"] = [1.0, 2.0]
    frame.to_parquet(tmp_path / "robust.parquet")
    out = tmp_path / "out"
    code = main(["refine", "--method", "constrained", "--from", str(tmp_path), "--top", "2",
                 "--params", ",".join(NAMES), "--samples", "2", "--steps", "30",
                 "--set", "t_max=1.0", "--out", str(out), "--json"])
    js = json.loads(capsys.readouterr().out)
    assert code == 0
    for key in ("optimizer", "params", "bounds", "starts", "ok_starts", "improved", "table",
                "log", "plot", "wall_s", "best"):
        assert key in js
    best = js["best"]
    for key in ("start_id", "design_id", "cost", "start_cost", "terms", "design",
                "start_design", "iterations", "pg_norm", "stop", "failure", "valid", "p_valid",
                "robust_cost", "start_robust_cost", "margins"):
        assert key in best
    assert best["valid"] and best["stop"] in ("kkt", "budget")
    assert best["design_id"] in (3, 4)
    assert {"shank_angle0_deg", "cg_offset", "l1", "k"} <= set(best["design"])
    assert set(best["margins"]) >= {"margin_upright", "margin_clearance", "margin_time"}
    assert len(js["per_start"]) == 2
    assert {r["stop"] for r in js["per_start"]} <= {"kkt", "budget"}
    table = pd.read_parquet(out / "refine.parquet")
    assert table["valid"].any() and (out / "refine.json").is_file()
    record = json.loads((out / "refine.json").read_text())  # enough to repeat the run
    assert set(record["bounds"]) == set(js["params"]) and "margin_offset" in record["settings"]
    assert set(record["start_from"]) in ({"from", "top"}, {"starts", "seed"})
