"""Bad input: each gets a clear ValueError naming the field, before anything compiles."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from strider_jax import Config, design_from_columns, make_design
from strider_jax.cli import main
from strider_jax.core.settings import parse_assignments, read_design_file


@pytest.mark.parametrize(("overrides", "match"), [
    ({"l3": 0.0}, r"l3 = 0\.0 .*\(0, inf\)"),
    ({"l4": -1.0}, r"l4 = -1\.0"),
    ({"c4": 1.5}, r"c4 = 1\.5 m lies outside its link.*0 <= c4 <= l4"),
    ({"c2": -0.01}, r"c2 = -0\.01"),
    ({"m2": 0.0}, r"m2 = 0\.0"),
    ({"I4": 0.0}, r"I4 = 0\.0 .*inertia must be positive"),
    ({"inertia_scale": -1.0}, r"inertia_scale"),
    ({"k": math.nan}, r"k = nan"),
    ({"kp": math.inf}, r"kp = inf"),
    ({"kd": -1.0}, r"kd = -1\.0"),
    ({"shank_angle0_deg": 120.0}, r"shank_angle0_deg = 120\.0 .*\[-90, 90\]"),
    ({"tau_max_rotator": 0.0}, r"tau_max_rotator"),
    ({"g": 0.0}, r"g = 0\.0"),
])
def test_invalid_design_parameter(overrides, match):
    with pytest.raises(ValueError, match=match):
        make_design(**overrides)


def test_invalid_batch_names_the_design():
    design = design_from_columns({"l3": np.array([0.5, 0.6, -0.1])}, 3)
    from strider_jax import simulate

    with pytest.raises(ValueError, match=r"l3 = -0\.1 \(design 2\)"):
        simulate(design)


def test_unknown_parameter():
    with pytest.raises(ValueError, match="unknown design parameter 'l5'"):
        make_design(l5=1.0)


@pytest.mark.parametrize(("changes", "match"), [
    ({"t_max": 0.0}, r"t_max = 0\.0 is invalid; allowed range \(0"),
    ({"t_max": -1.0}, r"t_max"),
    ({"dt": 0.5}, r"dt = 0\.5 is invalid; allowed range \[1e-05, 0\.02\] s"),
    ({"dt": 0.0}, r"dt = 0\.0"),
    ({"dt": math.nan}, r"dt = nan"),
    ({"contact": "sticky"}, r"contact = 'sticky' is invalid; allowed: lenient\|strict"),
    ({"precision": "f16"}, r"precision = 'f16'"),
    ({"penetration_tol": -1e-6}, r"penetration_tol = -1e-06 is invalid; allowed range \[0"),
    ({"penetration_tol": math.nan}, r"penetration_tol = nan"),
])
def test_invalid_config(changes, match):
    with pytest.raises(ValueError, match=match):
        Config(**changes)


def test_penetration_tol_defaults_to_the_precisions():
    """None (the default) is the precision's tolerance, also after ``replace``; a value
    given is kept in either precision."""
    assert Config().resolved_penetration_tol == 1e-6
    assert Config(precision="f32").resolved_penetration_tol == 1e-5
    assert Config().replace(precision="f32").resolved_penetration_tol == 1e-5
    assert Config(precision="f32", penetration_tol=2e-6).resolved_penetration_tol == 2e-6
    assert Config.from_dict(Config(precision="f32").to_dict()) == Config(precision="f32")


def test_set_parsing_errors():
    with pytest.raises(ValueError, match="unknown setting 'foo'"):
        parse_assignments(["foo=1"])
    with pytest.raises(ValueError, match="expected NAME=VALUE"):
        parse_assignments(["l3"])
    with pytest.raises(ValueError, match="l3 = 'abc' is not a number"):
        parse_assignments(["l3=abc"])
    with pytest.raises(ValueError, match="NaN is not allowed"):
        parse_assignments(["l3=nan"])
    assert parse_assignments(["l3=0.6", "contact=strict"]) == {"l3": 0.6, "contact": "strict"}


def test_design_file_errors(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_design_file(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("l3 = 0.6\nbogus = 1\n")
    with pytest.raises(ValueError, match="unknown setting 'bogus'"):
        read_design_file(bad)
    for text, match in (("l3 = true\n", r"l3 = True is not a number"),
                        ('l3 = "abc"\n', r"l3 = 'abc' is not a number"),
                        ("[settings]\nl3 = 0.6\n", r"settings must be a value, not a table")):
        bad.write_text(text)
        with pytest.raises(ValueError, match=r"design file '.*bad\.toml': " + match):
            read_design_file(bad)
    bad.write_text('l3 = 0.6\ncontact = "strict"\n')
    assert read_design_file(bad) == {"l3": 0.6, "contact": "strict"}


@pytest.mark.parametrize(("argv", "match"), [
    (["simulate", "--set", "l9=1"], "unknown setting 'l9'"),
    (["simulate", "--set", "c4=2"], "c4 = 2 m lies outside its link"),
    (["simulate", "--set", "dt=1"], "dt = 1.0 is invalid"),
])
def test_cli_errors_are_clear(argv, match, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("strider: error: ")
    assert match in err


def test_a_closed_pipe_ends_quietly(monkeypatch):
    """``strider top DIR | head -1``: the reader leaves while the command writes; the
    command ends with 141 (128 + SIGPIPE) and no traceback, also from ``--help``."""
    import os
    import sys

    from strider_jax.cli import _common

    def flood(args) -> None:
        print("row\n" * 100_000, end="")

    for argv, patch in ((["info", "nowhere"], True), (["top", "--help"], False)):
        read, write = os.pipe()
        os.close(read)
        saved = os.dup(1)
        os.dup2(write, 1)
        os.close(write)
        stream = os.fdopen(1, "w", closefd=False)
        monkeypatch.setattr(sys, "stdout", stream)
        if patch:
            monkeypatch.setattr(_common, "claim_outputs", flood)
        try:
            code = main(argv)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
            monkeypatch.undo()
        assert code == 141, argv


def test_a_per_design_objective_needs_one_row_a_design():
    """A per-design objective with too few rows is refused before anything compiles: JAX
    would read the missing rows as copies of the last one (out-of-range indices clamp)."""
    from strider_jax.refine import Objective, value_and_gradient

    design = design_from_columns({"l3": np.array([0.5, 0.6, 0.7])}, 3)
    one = Objective.cost()
    assert one.rows(3).linear.shape == (3, one.linear.shape[0])
    two = _repeated(one, 2)
    with pytest.raises(ValueError, match=r"one for each of the 3 designs"):
        value_and_gradient(design, two)
    with pytest.raises(ValueError, match=r"one for each of the 3 designs"):
        two.rows(3)
    assert _repeated(one, 3).rows(3).cost_weight.shape == (3,)


def _repeated(objective, n):
    """``objective`` repeated as ``n`` rows."""
    import jax

    return jax.tree.map(lambda x: np.broadcast_to(np.asarray(x), (n, *np.shape(x))), objective)


def test_report_refuses_a_robustness_table_of_another_sweep(tmp_path, capsys):
    """``strider report B --robust RA``, RA made from sweep A: refused before anything is
    written (the page showed A's best design as B's)."""
    import json

    sweep_b, robust_a = tmp_path / "B", tmp_path / "RA"
    sweep_b.mkdir()
    robust_a.mkdir()
    pd.DataFrame({"design_id": [0], "p_valid": [1.0]}).to_parquet(robust_a / "robust.parquet")
    (robust_a / "robust.json").write_text(json.dumps({"source": str(tmp_path / "A")}))
    out = tmp_path / "report.html"
    assert main(["report", str(sweep_b), "--robust", str(robust_a), "--out", str(out)]) == 2
    assert "is a robustness table of another sweep" in capsys.readouterr().err
    assert not out.exists()


def test_arrays_of_the_wrong_shape_are_refused_not_broadcast():
    """Each of these was read as something else with no error (review of 2026-12-25): a
    design field with fewer rows, a one-column point for a two-parameter box, a value
    table with a column too few, transposed release angles, a copy index past the last,
    a one-value column, a single id for many designs, and counts below one."""
    import jax.numpy as jnp

    from strider_jax.analysis.front_refinement import assign_starts
    from strider_jax.core.design import design_from_rows
    from strider_jax.core.names import design_ids
    from strider_jax.crosscheck.planar import rollout_mjx
    from strider_jax.refine import Objective, make_box, value_and_gradient
    from strider_jax.robust.perturb import unit_draws
    from strider_jax.sweep import Kernel
    from strider_jax.sweep.kernel import select_devices
    from strider_jax.tables.frames import best_rows

    three = design_from_columns({"l3": np.array([0.5, 0.6, 0.7])}, 3)
    short_k = three.replace(k=jnp.array([3.0, 9.0]))
    for call in (lambda: value_and_gradient(short_k, Objective.cost()),
                 lambda: _simulate(short_k)):
        with pytest.raises(ValueError, match=r"design field k has shape \(2,\); expected \(3,\)"):
            call()
    box = make_box(("l3", "l4"), {"l3": (0.5, 1.0), "l4": (0.8, 1.4)})
    with pytest.raises(ValueError, match=r"u has shape \(3, 1\); expected \(\.\.\., 2\)"):
        box.apply(three, jnp.asarray([[0.5], [0.0], [1.0]]))
    with pytest.raises(ValueError, match=r"u has shape \(2, 2\); expected \(2,\) or \(3, 2\)"):
        box.apply(three, jnp.zeros((2, 2)))
    kernel = Kernel(Config(t_max=0.3), ("l3", "k"), select_devices(1), 4)
    with pytest.raises(ValueError, match=r"values of shape \(4, 1\); expected \(4, 2\)"):
        kernel.put_values(np.ones((4, 1)))
    with pytest.raises(ValueError, match=r"values of shape \(4, 1\); expected \(4, 2\)"):
        kernel.apply(kernel.put_base(make_design()), jnp.ones((4, 1)))
    two = design_from_columns({"l3": np.array([0.5, 0.6])}, 2)
    with pytest.raises(ValueError, match=r"q0 has shape \(4, 2\); expected \(2, 4\)"):
        rollout_mjx(two, Config(), q0=np.zeros((4, 2)), n_steps=3)
    with pytest.raises(ValueError, match=r"copy index 10 is out of range; allowed: -4 \.\. 3"):
        unit_draws(4, 0).take(10)
    with pytest.raises(ValueError, match=r"column l3 has shape \(1,\); expected \(3,\)"):
        design_from_columns({"l3": [0.55], "l4": [1.0, 1.1, 1.2]}, 3)
    assert np.allclose(design_from_columns({"l3": 0.55}, 3).get("l3"), 0.55)  # a scalar: all
    with pytest.raises(ValueError, match=r"columns of unequal shapes"):
        design_from_rows({"l3": [0.5, 0.6, 0.7], "l4": [1.05]})
    with pytest.raises(ValueError, match=r"design_id has shape \(1,\); expected \(3,\)"):
        design_ids([7], 3)
    with pytest.raises(ValueError, match=r"design_id must hold integers"):
        design_ids([0.5, 1.0, 2.0], 3)
    assert design_ids(None, 3).tolist() == [0, 1, 2]
    frame = _frame()
    with pytest.raises(ValueError, match=r"n = -1 is invalid"):
        best_rows(frame, -1)
    assert len(best_rows(frame, 5)) == len(frame)
    values, weights = np.ones((3, 2)), np.ones((1, 2))
    with pytest.raises(ValueError, match=r"m = -1 is invalid"):
        assign_starts(values, np.zeros(3), weights, np.zeros(2), np.ones(2), -1)
    with pytest.raises(ValueError, match=r"violation has shape \(1,\); expected \(3,\)"):
        assign_starts(values, np.zeros(1), weights, np.zeros(2), np.ones(2), 2)


def _simulate(design):
    from strider_jax import simulate

    return simulate(design, Config(t_max=0.3))


def _frame():
    return pd.DataFrame({"design_id": [0, 1, 2], "cost": [3.0, 1.0, 2.0],
                         "valid": [True, True, False], "failure": ["ok", "ok", "ok"]})


def test_settings_hold_plain_numbers():
    """A NumPy number equals the Python number of its value, so settings holding one would
    share every cache and jit keyed on settings with the plain number's, though they trace
    otherwise: they are stored as Python floats and ints (NumPy ones are accepted: an
    np.float32 or np.int64 in range was refused as out of range)."""
    from strider_jax.refine.constrained import ALSettings
    from strider_jax.refine.robust import RobustSettings

    config = Config(t_max=np.float64(0.3), penetration_tol=np.float64(1e-5))
    assert type(config.t_max) is float and type(config.penetration_tol) is float
    assert config == Config(t_max=0.3, penetration_tol=1e-5)
    other = Config(t_max=np.float32(0.5), block_size=np.int64(25), switch_steps=np.int32(7))
    assert type(other.t_max) is float and other.t_max == float(np.float32(0.5))
    assert type(other.block_size) is int and type(other.switch_steps) is int
    with pytest.raises(ValueError, match="block_size = True is invalid"):
        Config(block_size=True)
    robust = RobustSettings(weight=np.float64(2.0), margin_offset=np.float64(0.1))
    assert type(robust.weight) is float and type(robust.margin_offset) is float
    assert type(ALSettings(tau=np.float64(0.4)).tau) is float



def _settings_cases():
    from strider_jax.analysis.front_refinement import FrontSettings
    from strider_jax.crosscheck.mjcf_tripod import TripodOptions
    from strider_jax.crosscheck.walk import WalkOptions
    from strider_jax.refine.constrained import ALSettings
    from strider_jax.refine.loop import RefineSettings
    from strider_jax.refine.robust import RobustSettings
    from strider_jax.robust.settings import RobustSettings as SweepRobust
    from strider_jax.robust.tolerances import Tolerances

    return [(SweepRobust, "samples", 4), (SweepRobust, "weight", 2.0),
            (SweepRobust, "cvar_alpha", 0.5), (RobustSettings, "margin_offset", 0.1),
            (RefineSettings, "steps", 5), (RefineSettings, "learning_rate", 0.01),
            (ALSettings, "max_evals", 7), (ALSettings, "chunk", 2),
            (FrontSettings, "weights", 3), (FrontSettings, "augmentation", 0.5),
            (Tolerances, "length", 0.01), (TripodOptions, "solver_iterations", 50),
            (TripodOptions, "friction", 0.8), (WalkOptions, "settle", 0.5)]


def test_every_setting_is_a_real_number_not_a_bool():
    """One rule (``core.config.is_integer``/``is_real``) for every numeric setting: a bool
    is refused by name (``True`` is an ``int`` in Python, so ``weight = True`` passed as 1),
    a NumPy number in range is taken and stored as a Python one."""
    for cls, name, good in _settings_cases():
        with pytest.raises(ValueError, match=rf"{name} = True is invalid"):
            cls(**{name: True})
        kept = getattr(cls(**{name: np.asarray(good)[()]}), name)
        assert kept == good and type(kept) is type(good), (cls.__name__, name, kept)
    from strider_jax.analysis.sensitivity import Box, sobol_analysis
    from strider_jax.analysis.studies import paper_studies
    from strider_jax.engines.fused import simulate_fused

    for call, name in ((lambda: paper_studies(n=True), "n"),
                       (lambda: sobol_analysis(Box(("l3",), (0.5,), (1.0,)), 8, chunk=True),
                        "chunk"),
                       (lambda: simulate_fused(make_design(), Config(), lanes=True), "lanes")):
        with pytest.raises(ValueError, match=rf"{name} = True is invalid"):
            call()

def test_empty_batches_answer_or_are_refused_clearly():
    """An empty batch through the fused engine gives empty results (it raised in a JAX
    gather); no starts, or no designs to stack, is refused by name (review of 2026-12-25)."""
    from strider_jax import simulate
    from strider_jax.core.design import stack_designs
    from strider_jax.refine import refine
    from strider_jax.refine.robust import refine_robust

    empty = design_from_columns({"l3": np.zeros(0)}, 0)
    result = simulate(empty, Config(engine="fused", contact="lenient", t_max=0.3,
                                    precision="f32")).result
    assert result.failure.shape == (0,) and result.cost.shape == (0,)
    with pytest.raises(ValueError, match="stack_designs needs at least one design"):
        stack_designs([])
    for call in (lambda: refine(empty, ("l3", "c4")), lambda: refine_robust(empty)):
        with pytest.raises(ValueError, match=r"batch shape \(0,\); expected \(N,\) with N >= 1"):
            call()


def test_a_set_value_keeps_the_designs_precision_and_counts_are_checked():
    """``Design.set`` casts the value to the field's dtype (an fp64 value in an fp32 design
    became fp64 under x64); ``starts_by_robust_cost`` refuses a count below
    one by name (review of 2026-12-25)."""
    from strider_jax.core.params import param
    from strider_jax.refine.robust import starts_by_robust_cost

    design = make_design().astype(np.float32)
    for name in ("l3", "k"):
        changed = design.set(name, np.float64(0.6))
        assert np.asarray(getattr(changed, param(name).field)).dtype == np.float32, name
    with pytest.raises(ValueError, match="n = 0 is invalid; allowed: an integer >= 1"):
        starts_by_robust_cost(design_from_columns({"l3": np.array([0.5, 0.6])}, 2), 0)


def test_an_inf_ranks_a_nan_does_not():
    """Ranking by a parameter that may be inf (a torque limit that is off): the inf rows
    rank (they were dropped); NaN rows never do."""
    from strider_jax.tables.frames import rank_order

    frame = pd.DataFrame({"design_id": [0, 1, 2, 3], "tau_max_flexure": [5.0, np.inf, 8.0, np.nan],
                          "valid": [True, True, False, True], "failure": ["ok"] * 4})
    assert rank_order(frame, "tau_max_flexure", ascending=False).tolist() == [1, 0, 2]
    assert rank_order(frame, "tau_max_flexure").tolist() == [0, 1, 2]


def test_simulate_under_user_transforms_and_in_the_other_precision():
    """Under the user's jit a batch runs on XLA (``auto`` picked the kernel engine, which
    crashed on a tracer); ``engine="kernel"`` says it cannot; ``simulate_step`` casts a
    design of the other precision (it failed in the scan's carry types) (review of
    2026-12-25)."""
    import jax
    import jax.numpy as jnp

    from strider_jax import simulate
    from strider_jax.physics.simulate import simulate_step

    cfg = Config(contact="lenient", t_max=0.05, precision="f32")
    batch = design_from_columns({"l3": np.array([0.5, 0.6])}, 2, dtype=jnp.float32)
    traced = jax.jit(lambda d: simulate(d, cfg).result.stride)(batch)
    np.testing.assert_allclose(traced, simulate(batch, cfg.replace(engine="xla")).result.stride,
                               rtol=1e-6)
    with pytest.raises(ValueError, match="engine = 'kernel' runs host arrays"):
        jax.jit(lambda d: simulate(d, cfg.replace(engine="kernel")).result.stride)(batch)
    one64 = make_design(l3=0.6)  # float64 (x64 is on in the tests)
    step = jax.jit(lambda d: simulate_step(d, cfg).result.stride)(one64)
    assert step.dtype == jnp.float32
    assert float(step) == pytest.approx(float(traced[1]), rel=1e-4)  # the same design in f32
    assert make_design(l3=np.float64(0.6), dtype=jnp.float32).length.dtype == jnp.float32
