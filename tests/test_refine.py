"""Gradient refinement: lower cost, bounds, batch = one at a time, failures, tables, CLI.

Every refinement uses one ``CONFIG`` and ``CHUNK``, so each compiled program serves every
test; with four free parameters ``derivatives="auto"`` takes forward mode
(:data:`strider_jax.refine.loop.FORWARD_MAX_PARAMS`).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from strider_jax import Config, make_design, stack_designs
from strider_jax.cli import main
from strider_jax.core.failure import Failure
from strider_jax.refine import (
    COST_TERMS,
    Box,
    RefineSettings,
    Stop,
    convergence_figure,
    convergence_frame,
    make_box,
    parse_bounds,
    parse_names,
    refine,
    refinement_table,
)

CONFIG = Config(contact="lenient", t_max=1.0)
CHUNK = 4
NAMES = ("l3", "l4", "c4", "k")
BOUNDS = {"l3": (0.45, 0.7), "l4": (0.5, 1.4), "c4": (0.3, 0.5), "k": (3.0, 7.0)}


@pytest.fixture(scope="module")
def nominal():
    """The paper's design refined over the default (paper) box."""
    messages: list[str] = []
    ref = refine(make_design(), NAMES, config=CONFIG,
                 settings=RefineSettings(steps=10, chunk=CHUNK), log=messages.append)
    return ref, messages


@pytest.fixture(scope="module")
def starts():
    """Two ok starts and one whose start pose does not exist (l4 too short)."""
    return [make_design(), make_design(l3=0.6, c4=0.35, k=4.0), make_design(l4=0.5)]


@pytest.fixture(scope="module")
def batched(starts):
    return refine(stack_designs(starts), NAMES, BOUNDS, CONFIG,
                  RefineSettings(steps=6, chunk=CHUNK))


def test_refinement_strictly_lowers_the_nominal_cost(nominal):
    ref, messages = nominal
    run = ref.run
    assert run.result0.failure[0] == int(Failure.OK)
    assert run.result.failure[0] == int(Failure.OK)
    assert run.value[0] < run.value0[0] - 1.0  # 12.66 -> about 4.5 in 10 steps
    assert float(run.result.cost[0]) == pytest.approx(run.value[0], rel=1e-12)
    assert ref.best == 0
    assert messages and messages[0].startswith("step    1")
    # the convergence log: the best value never increases
    best = run.history["best_value"][:, 0]
    assert np.all(np.diff(best) <= 0.0)


def test_bounds_are_respected(nominal, batched):
    ref, _ = nominal
    for r in (ref, batched):
        box = r.run.box
        for design in (r.start, r.final):
            theta = box.values(design)
            assert np.all(theta >= np.asarray(box.low)) and np.all(theta <= np.asarray(box.high))
    assert batched.run.box.low == tuple(BOUNDS[n][0] for n in NAMES)
    # parameters that are not free are untouched
    np.testing.assert_array_equal(np.asarray(batched.final.mass), np.asarray(batched.start.mass))


def test_batch_equals_one_at_a_time(starts, batched):
    for i, start in enumerate(starts):
        single = refine(start, NAMES, BOUNDS, CONFIG, RefineSettings(steps=6, chunk=CHUNK))
        np.testing.assert_allclose(single.run.u[0], batched.run.u[i], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(single.run.value[0], batched.run.value[i], rtol=1e-9)
        assert single.run.iterations[0] == batched.run.iterations[i]
        assert single.run.stop[0] == batched.run.stop[i]
        np.testing.assert_allclose(single.run.history["best_value"][:, 0],
                                   batched.run.history["best_value"][: len(
                                       single.run.history["best_value"]), i], rtol=1e-9)


def test_failed_start_is_reported_not_refined(batched):
    run = batched.run
    assert run.result0.failure[2] == int(Failure.INFEASIBLE_START)
    assert run.stop[2] == int(Stop.FAILED_START)
    assert run.iterations[2] == 0
    np.testing.assert_array_equal(run.u[2], run.u0[2])
    assert batched.best in (0, 1)
    assert run.value[batched.best] < run.value0[batched.best]


def test_tables_and_plot(batched, tmp_path):
    table = refinement_table(batched, design_id=[10, 11, 12])
    assert list(table["design_id"]) == [10, 11, 12]
    for name in ("l3", "m4", "I4", "inertia_scale"):
        assert f"start_{name}" in table and f"final_{name}" in table
    for term in COST_TERMS:
        assert f"start_{term}" in table and f"final_{term}" in table
    assert list(table["failure"].astype(str)) == ["ok", "ok", "infeasible_start"]
    assert table["stop"].iloc[2] == "failed_start"
    assert table["best"].sum() == 1
    assert table.loc[table["best"], "failure"].astype(str).item() == "ok"
    assert table["improved"].iloc[:2].all() and not table["improved"].iloc[2]
    assert table["valid"].tolist() == np.asarray(batched.run.result.valid).tolist()
    assert table["start_valid"].tolist() == np.asarray(batched.run.result0.valid).tolist()
    table.to_parquet(tmp_path / "refine.parquet")
    frame = convergence_frame(batched.run)
    assert len(frame) == batched.run.history["value"].size
    assert set(frame.columns) >= {"step", "start_id", "value", "best_value", "pg_norm",
                                  "alpha", "accepted", "trial_value", "trial_failure",
                                  "trial_valid"}
    assert frame["trial_valid"].iloc[:len(table)].tolist() == table["start_valid"].tolist()
    fig = convergence_figure(frame, best=batched.best)
    fig.savefig(tmp_path / "convergence.png")
    assert (tmp_path / "convergence.png").stat().st_size > 0


def test_a_valid_start_accepts_only_valid_trials(nominal):
    """The cost has no term for the margins without a failure code (clearance, upright), so
    an ok trial may lower it by leaving the valid region: from a start that makes a valid
    step such a trial is infeasible (rejected); from one that does not, an ok trial is."""
    import dataclasses

    import jax

    from strider_jax.refine.loop import _feasible

    result = jax.tree.map(lambda x: np.concatenate([np.asarray(x)] * 2), nominal[0].run.result)
    result = dataclasses.replace(result, failure=np.zeros(2, np.int32),
                                 valid=np.array([True, False]))
    value, grad_u = np.ones(2), np.zeros((2, len(NAMES)))
    design = stack_designs([make_design()] * 2)
    assert _feasible(value, grad_u, result, design).tolist() == [True, True]
    assert _feasible(value, grad_u, result, design, np.array([True, True])).tolist() == [
        True, False]
    assert _feasible(value, grad_u, result, design, np.array([False, False])).tolist() == [
        True, True]


def _sweep_dir(tmp_path):
    """A results directory of a 4-design sweep (through strider_jax.sweep if present)."""
    out = tmp_path / "sweep"
    try:
        from strider_jax.sweep import run_sweep
    except ImportError:
        run_sweep = None
    if run_sweep is not None:
        spec = tmp_path / "spec.toml"
        spec.write_text(
            "[settings]\ncontact = \"lenient\"\nt_max = 1.0\n\n"
            "[axes]\nl3 = [0.5, 0.55]\nc4 = [0.40, 0.45]\n"
        )
        run_sweep(spec, out, quiet=True)
        return out
    from strider_jax import simulate
    from strider_jax.tables.frames import results_frame

    designs = stack_designs([make_design(l3=a, c4=b) for a in (0.5, 0.55) for b in (0.4, 0.45)])
    out.mkdir()
    results_frame(designs, simulate(designs, CONFIG).result).to_parquet(out / "chunk.parquet")
    return out


def test_cli_refine_from_sweep(tmp_path, capsys):
    source = _sweep_dir(tmp_path)
    out = tmp_path / "refined"
    code = main(["refine", "--from", str(source), "--top", "2", "--steps", "4",
                 "--chunk", str(CHUNK), "--set", "t_max=1.0", "--set", "contact=lenient",
                 "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["starts"] == 2 and summary["ok_starts"] == 2
    best = summary["best"]
    assert best["failure"] == "ok" and best["cost"] <= best["start_cost"]
    assert set(best["design"]) == set(NAMES)
    import pandas as pd

    table = pd.read_parquet(out / "refine.parquet")
    assert len(table) == 2
    assert (out / "convergence.png").is_file() and (out / "convergence.parquet").is_file()
    settings = json.loads((out / "refine.json").read_text())
    assert settings["method"] == "cost" and settings["config"]["t_max"] == 1.0
    assert settings["config"]["contact"] == "lenient"
    # enough to repeat the run (review of 2026-12-25): the box as used, every optimiser
    # setting, where the starts came from
    assert settings["bounds"] == {k: list(v) for k, v in summary["bounds"].items()}
    assert settings["settings"]["steps"] == 4 and settings["settings"]["chunk"] == CHUNK
    assert settings["start_from"] == {"from": str(source), "top": 2}


def test_cli_refine_keeps_an_earlier_runs_settings_without_force(tmp_path, capsys):
    """A folder holding only an earlier run's ``refine.json`` is refused (before any
    compilation) unless ``--force``, and the file is left as it was."""
    out = tmp_path / "refined"
    out.mkdir()
    (out / "refine.json").write_text('{"method": "constrained"}')
    assert main(["refine", "--set", "t_max=1.0", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "refine.json" in err and "--force" in err
    assert (out / "refine.json").read_text() == '{"method": "constrained"}'


def test_cli_refine_from_set_with_random_starts(tmp_path, capsys):
    out = tmp_path / "refined"
    code = main(["refine", "--set", "t_max=1.0", "--set", "contact=lenient", "--starts", "2",
                 "--steps", "3",
                 "--chunk", str(CHUNK), "--bounds", "l3=0.5:0.6", "--out", str(out)])
    text = capsys.readouterr().out
    assert code == 0
    assert "best: start" in text and "wrote" in text
    import pandas as pd

    table = pd.read_parquet(out / "refine.parquet")
    assert len(table) == 2
    assert table["final_l3"].between(0.5, 0.6).all()


def test_bad_input_is_refused_before_compiling(capsys):
    with pytest.raises(ValueError, match="unknown design parameter 'l9'"):
        parse_names("l3,l9")
    with pytest.raises(ValueError, match="expected NAME=LO:HI"):
        parse_bounds(["l3=0.5"])
    with pytest.raises(ValueError, match="LO and HI must be numbers"):
        parse_bounds(["l3=a:b"])
    with pytest.raises(ValueError, match="need finite LO < HI"):
        make_box(("l3",), {"l3": (0.8, 0.6)})
    with pytest.raises(ValueError, match=r"leave its allowed range \(0, inf\)"):
        make_box(("l3",), {"l3": (-1.0, 0.6)})
    with pytest.raises(ValueError, match="not free"):
        make_box(("l3",), {"l4": (1.0, 1.2)})
    with pytest.raises(ValueError, match="cost weight"):
        Box(("w1",), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="optimizer = 'sgd'"):
        RefineSettings(optimizer="sgd")
    with pytest.raises(ValueError, match="steps = 0"):
        RefineSettings(steps=0)
    assert main(["refine", "--params", "l3,zz", "--out", "unused"]) == 2
    assert "unknown design parameter 'zz'" in capsys.readouterr().err
    # an option the method does not read is refused, not ignored
    for argv, message in ((["--weights", "3"], "--weights applies to --method front, not to "
                                               "--method cost"),
                          (["--samples", "4"], "--samples applies to --method constrained or "
                                               "front, not to --method cost"),
                          (["--method", "constrained", "--optimizer", "adam"],
                           "--optimizer applies to --method cost"),
                          (["--lr", "0.1"], "--lr is the Adam step")):
        assert main(["refine", *argv, "--out", "unused"]) == 2
        assert message in capsys.readouterr().err


def test_default_bounds():
    box = make_box(("l3", "c4", "k", "I4", "shank_angle0_deg"))
    assert box.low[:2] == (0.5, 0.0) and box.high[:2] == (1.5, 0.75)
    assert (box.low[2], box.high[2]) == (2.5, 7.5)
    design = make_design()
    m4, c4, l4 = (float(np.asarray(x)[3]) for x in (design.mass, design.cg, design.length))
    assert box.high[3] == pytest.approx(m4 * c4 * (l4 - c4))
    assert (box.low[4], box.high[4]) == (-30.0, 30.0)
    assert hash(box) == hash(make_box(("l3", "c4", "k", "I4", "shank_angle0_deg")))


def test_auto_derivatives_are_forward_for_a_few_parameters():
    """``auto`` takes forward mode up to FORWARD_MAX_PARAMS free parameters (measured faster
    there), reverse above; an explicit choice stands."""
    from strider_jax.refine.loop import FORWARD_MAX_PARAMS, minimize_derivatives

    few = make_box(NAMES, BOUNDS, make_design())
    many = make_box(("l1", "l2", "l3", "l4", "c1", "c2", "c3", "c4", "k"), None, make_design())
    assert few.size <= FORWARD_MAX_PARAMS < many.size
    assert minimize_derivatives(RefineSettings(), few) == "forward"
    assert minimize_derivatives(RefineSettings(), many) == "reverse"
    assert minimize_derivatives(RefineSettings(derivatives="reverse"), few) == "reverse"
    assert minimize_derivatives(RefineSettings(derivatives="forward"), many) == "forward"
