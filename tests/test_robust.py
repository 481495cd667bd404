"""Robustness to tolerances: p_valid, the continuity of robust_cost, gradients, the CLI."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from finite_differences import assert_grad_matches_central_differences
from strider_jax import Config, make_design, stack_designs
from strider_jax.analysis.robustness import load_robust
from strider_jax.cli import main
from strider_jax.core.names import MARGIN_NAMES
from strider_jax.physics.simulate import simulate_step
from strider_jax.robust.objective import (
    aggregate,
    copy_costs,
    evaluate_robust,
    hinge,
    robust_objective,
)
from strider_jax.robust.perturb import perturb, unit_draws
from strider_jax.robust.tolerances import Tolerances

# a trailing-shank design that steps validly in lift-off contact, with margins to spare
# (clearance ~7 cm, landing ~5 deg from upright), and the paper's Table 2 design, which
# lands behind and leaning 26 deg: far outside the valid region.
GOOD = {"l3": 0.505, "l4": 1.253, "c4": 0.219, "k": 6.655, "shank_angle0_deg": -13.395}
CONFIG = Config(contact="liftoff", t_max=1.0)
S = 4


@pytest.fixture(scope="module")
def good_and_paper():
    designs = stack_designs([make_design(GOOD), make_design()])
    return designs, evaluate_robust(designs, samples=S, seed=1, config=CONFIG)


def test_p_valid_inside_and_outside(good_and_paper):
    _, r = good_and_paper
    np.testing.assert_array_equal(r.p_valid, [1.0, 0.0])
    assert np.asarray(r.nominal.valid).tolist() == [True, False]
    assert r.penalty[0] == 0.0 and r.penalty[1] > 1.0
    # a valid copy costs its raw Table 1 cost: robust_cost is the mean raw cost
    assert r.robust_cost[0] == pytest.approx(r.mean_cost[0], rel=1e-12)
    raw = sum(np.asarray(getattr(r.copies, f"cost_{t}"))
              for t in ("ratio", "velocity", "cg", "stride"))
    assert r.mean_cost == pytest.approx(raw.mean(axis=1), rel=1e-12)
    summary = r.margin_summary()
    assert set(summary) == set(MARGIN_NAMES)
    for stats in summary.values():
        assert np.all(stats["min"] <= stats["mean"])


def test_robust_cost_is_continuous_where_one_copy_turns_invalid(good_and_paper):
    designs, r = good_and_paper
    clearance = np.asarray(r.copies.max_clearance)[0]
    worst = float(clearance.min())
    eps = 1e-7
    good = jax.tree.map(lambda x: x[0], designs)
    pair = stack_designs([good.set("min_clearance", worst - eps),
                          good.set("min_clearance", worst + eps)])
    r2 = evaluate_robust(pair, samples=S, seed=1, config=CONFIG)
    np.testing.assert_array_equal(r2.p_valid, [1.0, 1.0 - 1.0 / S])  # one copy fails ...
    assert abs(r2.robust_cost[1] - r2.robust_cost[0]) < 1e-9          # ... without a jump
    assert r2.robust_cost[1] > r2.robust_cost[0]
    # further past the boundary the penalty grows: 1 mm = 0.2 scales -> (0.2^2 / 2) / S
    far = evaluate_robust(stack_designs([good.set("min_clearance", worst + 1e-3)] * 2),
                          samples=S, seed=1, config=CONFIG)
    assert far.robust_cost[0] - r2.robust_cost[0] == pytest.approx(0.02 / S, rel=1e-3)


def test_hinge_and_cvar():
    x = jnp.array([-1.0, 0.0, 0.5, 1.0, 3.0])
    np.testing.assert_allclose(hinge(x), [0.0, 0.0, 0.125, 0.5, 2.5])
    g = jax.vmap(jax.grad(hinge))(x)
    np.testing.assert_allclose(g, [0.0, 0.0, 0.5, 1.0, 1.0])
    costs = jnp.array([[1.0, 4.0, 2.0, 3.0]])
    assert float(aggregate(costs, 1.0)[0]) == 2.5
    assert float(aggregate(costs, 0.5)[0]) == 3.5
    assert float(aggregate(costs, 0.01)[0]) == 4.0


def test_cvar_of_the_copies(good_and_paper):
    designs, r = good_and_paper
    cvar = evaluate_robust(designs, samples=S, seed=1, config=CONFIG, cvar_alpha=0.5)
    np.testing.assert_array_equal(cvar.p_valid, r.p_valid)
    assert np.all(cvar.robust_cost >= r.robust_cost - 1e-12)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"samples": 0}, r"samples = 0 is invalid; allowed: an integer >= 1"),
    ({"cvar_alpha": 0.0}, r"cvar_alpha = 0\.0 is invalid; allowed range \(0, 1\]"),
    ({"cvar_alpha": 1.5}, r"cvar_alpha = 1\.5 is invalid"),
    ({"weight": -1.0}, r"^weight = -1\.0 is invalid; allowed: a finite number >= 0"),
])
def test_bad_arguments_before_compiling(kwargs, match, monkeypatch):
    import strider_jax.robust.objective as robust

    monkeypatch.setattr(robust, "simulate", lambda *a: pytest.fail("compiled"))
    with pytest.raises(ValueError, match=match):
        evaluate_robust(make_design(), **kwargs)
    with pytest.raises(ValueError, match=r"min_clearance = -0\.01 is invalid"):
        evaluate_robust(make_design().set("min_clearance", -0.01), samples=2)
    with pytest.raises(ValueError, match=r"tolerances\.length = -1"):
        evaluate_robust(make_design(), Tolerances(length=-1))


@pytest.mark.slow
def test_gradients_match_central_differences():
    """d/d(l3, c4, k) of robust_cost (mean and CVaR) and of the copies' mean margins
    (forward mode, through the early-exit loop)."""
    names = ("l3", "c4", "k")
    base = make_design(GOOD)
    draws = unit_draws(2, seed=1)
    config = Config(contact="liftoff", t_max=0.9)
    tol = Tolerances()
    shown = ("margin_clearance", "margin_ahead", "margin_upright", "margin_fall")

    def outputs(x):
        design = base
        for i, name in enumerate(names):
            design = design.set(name, x[i])
        copies = perturb(design, tol, draws)
        res = jax.vmap(lambda d: simulate_step(d, config).result)(copies)
        raw, penalty = copy_costs(res, config.failure_penalty)
        return jnp.stack([aggregate(raw + penalty), aggregate(raw + penalty, 0.5),
                          *[jnp.mean(getattr(res, m)) for m in shown]])

    x = jnp.array([GOOD[n] for n in names])
    jac = np.asarray(jax.jit(jax.jacfwd(outputs))(x))
    assert np.all(np.isfinite(jac))
    f = jax.jit(outputs)
    for i, name in enumerate(names):
        h = 1e-6 * max(1.0, abs(float(x[i])))
        e = jnp.zeros(len(names)).at[i].set(h)
        fd = np.asarray((f(x + e) - f(x - e)) / (2 * h))
        for j, out in enumerate(("robust_cost", "robust_cost cvar 0.5", *shown)):
            assert jac[j, i] == pytest.approx(fd[j], rel=2e-4, abs=1e-7), (out, name)


@pytest.mark.slow
def test_robust_objective_reverse_mode_gradient():
    """jax.grad of robust_objective (the scan loop) against central differences."""
    names = ("l3", "k")
    base = make_design(GOOD)
    draws = unit_draws(1, seed=1)
    config = Config(contact="liftoff", t_max=0.8, dt=2e-3, early_exit=False)

    def cost(x):
        design = base.set("l3", x[0]).set("k", x[1])
        return robust_objective(design, draws, Tolerances(), config)[0]

    assert_grad_matches_central_differences(cost, jnp.array([GOOD[n] for n in names]), names,
                                            rel=2e-4)


def test_cli_robust(tmp_path, capsys):
    spec = tmp_path / "s.toml"
    spec.write_text('[settings]\ncontact = "liftoff"\nt_max = 1.0\n'
                    + "".join(f"{k} = {v}\n" for k, v in GOOD.items() if k != "l3")
                    + "[axes]\nl3 = { values = [0.505, 1.2] }\n"
                    + "[tolerances]\nlength = 0.001\n")
    assert main(["sweep", str(spec), "--out", str(tmp_path / "sw"), "--quiet"]) == 0
    out = tmp_path / "rob"
    capsys.readouterr()
    # bad input: nothing compiles, nothing is written
    assert main(["robust", str(tmp_path / "sw"), "--samples", "0", "--out", str(out)]) == 2
    assert "samples = 0 is invalid" in capsys.readouterr().err and not out.exists()
    assert main(["robust", str(tmp_path / "sw"), "--cvar", "2", "--out", str(out)]) == 2
    assert "--cvar = 2.0 is invalid" in capsys.readouterr().err and not out.exists()
    argv = ["robust", str(tmp_path / "sw"), "--top", "2", "--samples", "3", "--out", str(out),
            "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == 3 and report["contact"] == "liftoff"
    assert report["tolerances"]["length"] == 0.001  # from the spec's [tolerances]
    designs = report["designs"]
    assert 1 <= len(designs) <= 2
    first = designs[0]
    assert {"design_id", "p_valid", "robust_cost", "margins", "params"} <= set(first)
    assert set(first["margins"]) == set(MARGIN_NAMES) and set(first["params"]) == {"l3"}
    table = load_robust(out)
    assert isinstance(table, pd.DataFrame) and len(table) == len(designs)
    assert table["design_id"].tolist() == [d["design_id"] for d in designs]
    np.testing.assert_allclose(table["p_valid"], [d["p_valid"] for d in designs])
    assert main(argv) == 2
    assert "exists; pass --force" in capsys.readouterr().err
    assert main([*argv, "--force"]) == 0


def test_robust_designs_perturb_rod_inertias_as_rods(monkeypatch):
    """A results table holds every inertia resolved; ``strider robust`` must take a rod
    inertia as the rod formula's, so that each copy's inertia follows its own perturbed
    length and mass (it took them as given: copies' inertias 3-4 % off, p_valid 0.5625
    against 0.625; review of 2026-12-25). An inertia set apart from the formula stays given."""
    from strider_jax.analysis import robustness
    from strider_jax.core.design import design_to_columns

    seen = []

    def capture(design, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003
        seen.append(design)
        raise RuntimeError("captured")

    monkeypatch.setattr(robustness, "evaluate_robust", capture)
    cols = design_to_columns(stack_designs([make_design(GOOD),
                                            make_design({**GOOD, "I3": 0.05})]))
    frame = pd.DataFrame({**cols, "design_id": [0, 1], "valid": [True, True],
                          "failure": ["ok", "ok"], "cost": [1.0, 2.0]})
    with pytest.raises(RuntimeError, match="captured"):
        robustness.robust_designs(frame, CONFIG, top=2, samples=S)
    given = np.asarray(seen[0].inertia_given)
    assert not given[0].any() and given[1].tolist() == [False, False, True, False]
