"""Local (autodiff) and global (Sobol) sensitivity."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pandas as pd
import pytest

from strider_jax import Config, make_design, simulate, stack_designs
from strider_jax.analysis.sensitivity import (
    MIN_BLOCKS,
    Box,
    box_from_spec,
    local_sensitivity,
    sobol_analysis,
    sobol_indices,
    sobol_sample,
)
from strider_jax.cli import main
from strider_jax.core.names import METRIC_NAMES
from strider_jax.plots.sensitivity import elasticity_figure, sobol_figure

PARAMS = ("l3", "l4", "c4", "k", "m4", "I4", "phi0")
FD_METRICS = ("step_time", "stride", "max_clearance", "impact_vy", "cost")
LENIENT = Config(contact="lenient")  # the numbers below are those of the paper's model


@pytest.fixture(scope="module")
def local():
    return local_sensitivity(make_design(), LENIENT, params=PARAMS)


def test_local_jacobian_matches_central_differences(local):
    h = 1e-6
    base = local.design
    designs = [make_design(**{p: base[p] + s * h}) for p in PARAMS for s in (1, -1)]
    # padded to the batch shape of tests/test_plots.py's grid: one compile per suite
    designs += [make_design()] * (18 - len(designs))
    res = simulate(stack_designs(designs), LENIENT).result
    for i, p in enumerate(PARAMS):
        for m in FD_METRICS:
            v = np.asarray(getattr(res, m))
            fd = (v[2 * i] - v[2 * i + 1]) / (2 * h)
            jac = local.table("jacobian").loc[m, p]
            assert jac == pytest.approx(fd, rel=1e-4, abs=1e-6), (m, p)


def test_local_elasticity_definition(local):
    j = local.table("jacobian")
    e = local.table()
    for m in FD_METRICS:
        value = local.values[local.metrics.index(m)]
        for p in PARAMS:
            if p == "phi0":
                assert np.isnan(e.loc[m, p])  # p = 0: undefined
            else:
                assert e.loc[m, p] == pytest.approx(j.loc[m, p] * local.design[p] / value)
    # the cost is linear in w2 with coefficient cost_velocity: elasticity is their ratio
    assert local.values[local.metrics.index("cost")] > 0
    assert local.failure.label == "ok"
    assert local.metrics == METRIC_NAMES


def test_inertia_derivatives_follow_the_rod_formula(local):
    """d/d m4 includes the rod inertia's change: d/dm4|rod = d/dm4|I + dI4/dm4 d/dI4."""
    d = make_design()
    fixed = local_sensitivity(d.set("I4", float(d.link_inertias()[3])), LENIENT,
                              params=PARAMS)
    j, jf = local.table("jacobian"), fixed.table("jacobian")
    dI_dm = float(d.inertia_scale) * 1.3**2 / 12.0
    for m in FD_METRICS:
        assert j.loc[m, "m4"] == pytest.approx(jf.loc[m, "m4"] + dI_dm * jf.loc[m, "I4"],
                                               rel=1e-8, abs=1e-10)
        assert j.loc[m, "I4"] == pytest.approx(jf.loc[m, "I4"], rel=1e-10)


@pytest.mark.slow
def test_local_reverse_equals_forward(local):
    rev = local_sensitivity(make_design(), LENIENT, params=PARAMS, mode="rev")
    np.testing.assert_allclose(rev.jacobian, local.jacobian, rtol=1e-8, atol=1e-10)


def test_local_bad_input():
    d = make_design()
    with pytest.raises(ValueError, match="mode = 'sideways'"):
        local_sensitivity(d, mode="sideways")
    with pytest.raises(ValueError, match="unknown design parameter 'zz'"):
        local_sensitivity(d, params=("zz",))
    with pytest.raises(ValueError, match="tau_max_rotator = inf is not finite"):
        local_sensitivity(d, params=("tau_max_rotator",))
    with pytest.raises(ValueError, match="one design"):
        local_sensitivity(stack_designs([d, d]))


def test_cli_local_json_and_chart(local, tmp_path, capsys):
    out = tmp_path / "elas.png"
    assert main(["sensitivity", "local", "--set", "contact=lenient", "--params", ",".join(PARAMS),
                 "--json",
                 "--out", str(out)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert list(data) == ["design", "jacobian", "elasticity", "provenance"]
    assert set(data["jacobian"]) == set(METRIC_NAMES)
    assert set(data["jacobian"]["cost"]) == set(PARAMS)
    assert data["design"]["l3"] == 0.5
    assert data["jacobian"]["step_time"]["l3"] == pytest.approx(
        local.table("jacobian").loc["step_time", "l3"], rel=1e-12)
    assert data["elasticity"]["cost"]["phi0"] is None
    assert out.stat().st_size > 1000


def test_cli_local_table_and_failed_design(local, capsys):
    assert main(["sensitivity", "local", "--set", "contact=lenient", "--params",
                 ",".join(PARAMS)]) == 0
    text = capsys.readouterr().out
    lines = {ln.split()[0]: ln.split() for ln in text.splitlines()[2:] if ln.strip()}
    assert set(PARAMS) <= set(lines)
    assert float(lines["l3"][2]) == pytest.approx(local.table().loc["cost", "l3"], abs=1e-3)
    assert main(["sensitivity", "local", "--set", "l4=1.0", "--params",
                 ",".join(PARAMS)]) == 2
    assert "infeasible_start" in capsys.readouterr().err
    assert main(["sensitivity", "local", "--metrics", "cost,nope"]) == 2
    assert "unknown metric 'nope'" in capsys.readouterr().err


def test_elasticity_figure_bars(local):
    fig = elasticity_figure(local.table(), ("cost", "step_time"), top=4)
    for ax, m in zip(fig.axes, ("cost", "step_time"), strict=True):
        bars = [p for p in ax.patches if p.get_gid() == f"elasticity-{m}"]
        e = local.table().loc[m].dropna()
        top = e.abs().sort_values(ascending=False).iloc[:4]
        assert sorted(abs(b.get_width()) for b in bars) == pytest.approx(sorted(top))


# ------------------------------------------------------------------------------ Sobol

LINEAR_BOX = Box(("l3", "c4", "k"), (0.5, 0.1, 1.0), (1.5, 0.7, 10.0))


def _fake_evaluate(fail_above: float | None = None):
    """An analytic stand-in for the engine: every metric is ``4 x1 + 2 x2`` with the box
    mapped to the unit cube; designs with ``x1 > fail_above`` fail (cost = penalty)."""
    def evaluate(columns, base_settings, config, chunk):
        x1 = (columns["l3"] - 0.5) / 1.0
        x2 = (columns["c4"] - 0.1) / 0.6
        x3 = (columns["k"] - 1.0) / 9.0
        y = 4.0 * x1 + 2.0 * x2 + 0.0 * x3
        failed = np.zeros(len(y), bool) if fail_above is None else x1 > fail_above
        data = {"design_id": np.arange(len(y)), **columns}
        for m in METRIC_NAMES:
            data[m] = y
        data["cost"] = np.where(failed, config.failure_penalty, y)
        labels = np.where(failed, "fell", "ok")
        from strider_jax.tables.frames import FAILURE_DTYPE

        data["failure"] = pd.Categorical(labels, dtype=FAILURE_DTYPE)
        return pd.DataFrame(data)

    return evaluate


def test_sobol_linear_model_analytic():
    """y = 4 x1 + 2 x2 with x uniform on [0, 1]: S1 = ST = (0.8, 0.2, 0)."""
    res, frame = sobol_analysis(LINEAR_BOX, 1024, outputs=["cost", "stride"],
                                evaluate=_fake_evaluate(), num_resamples=50)
    assert len(frame) == 1024 * 5 and res.n_failed == 0
    for out in ("cost", "stride"):
        ind = res.indices[out]
        np.testing.assert_allclose(ind.S1, [0.8, 0.2, 0.0], atol=0.03)
        np.testing.assert_allclose(ind.ST, [0.8, 0.2, 0.0], atol=0.03)
        assert np.all(ind.S1_conf[:2] > 0) and np.all(ind.S1_conf < 0.1)
    assert "failed" in res.skipped  # no failures: the indicator does not vary
    # the bootstrap intervals are reproducible at the default seed 0 (SALib leaves a seed of
    # 0 unseeded: it drew them from NumPy's global generator; review of 2026-12-25)
    again = sobol_indices(LINEAR_BOX, frame, 1024, outputs=["cost"], num_resamples=50)
    np.random.seed(12345)  # noqa: NPY002 (the global generator, whose state must not matter)
    third = sobol_indices(LINEAR_BOX, frame, 1024, outputs=["cost"], num_resamples=50)
    np.testing.assert_array_equal(again.indices["cost"].S1_conf, third.indices["cost"].S1_conf)
    np.testing.assert_array_equal(again.indices["cost"].S1_conf, res.indices["cost"].S1_conf)
    from strider_jax.analysis.sensitivity import _salib_seed

    assert [_salib_seed(s) for s in (0, 1, -1, 2**40)] == [1, 2, 2**32 - 1, 2**40 % (2**32 - 1) + 1]
    assert all(1 <= _salib_seed(s) < 2**32 for s in (-(2**33), -1, 0, 2**32 - 2, 2**32 - 1))


def test_sobol_second_order_interaction():
    """y = x1 x2 (unit cube): S12 = 1/7 of the variance is the interaction, x3 inert."""
    def evaluate(columns, base_settings, config, chunk):
        frame = _fake_evaluate()(columns, base_settings, config, chunk)
        x1 = (columns["l3"] - 0.5) / 1.0
        x2 = (columns["c4"] - 0.1) / 0.6
        frame["cost"] = x1 * x2
        return frame

    res, frame = sobol_analysis(LINEAR_BOX, 1024, outputs=["cost"], second_order=True,
                                evaluate=evaluate, num_resamples=20)
    assert len(frame) == 1024 * 8
    ind = res.indices["cost"]
    # Var(x1 x2) = 7/144; first order parts 1/48 each, interaction 1/144
    np.testing.assert_allclose(ind.S1[:2], [3 / 7, 3 / 7], atol=0.04)
    assert ind.S2[0, 1] == pytest.approx(1 / 7, abs=0.05)
    assert abs(ind.S2[0, 2]) < 0.05
    data = res.to_json()["indices"]["cost"]
    assert data["S2"]["l3,c4"] == pytest.approx(ind.S2[0, 1])


def test_sobol_failed_designs_are_explicit():
    ev = _fake_evaluate(fail_above=0.75)
    res, frame = sobol_analysis(LINEAR_BOX, 256, outputs=["cost", "stride"], evaluate=ev,
                                num_resamples=50)
    failed = (frame["failure"] != "ok").to_numpy()
    assert res.n_failed == failed.sum() > 0
    complete = ~failed.reshape(256, 5).any(axis=1)
    # auto: the cost keeps every block (failure penalty), other metrics drop failed blocks
    assert res.indices["cost"].policy == "penalty"
    assert res.indices["cost"].blocks_used == 256
    assert res.indices["stride"].policy == "drop-blocks"
    assert res.indices["stride"].blocks_used == complete.sum() < 256
    assert res.indices["stride"].reliable == (complete.sum() >= 64)
    assert res.indices["cost"].reliable
    # failure is driven by l3 alone
    ind = res.indices["failed"]
    assert ind.ST[0] > 0.8 and abs(ind.ST[1]) < 0.05 and abs(ind.ST[2]) < 0.05
    pen, _ = sobol_analysis(LINEAR_BOX, 256, outputs=["stride"], failed="penalty",
                            evaluate=ev, num_resamples=50)
    assert pen.indices["stride"].blocks_used == 256
    with pytest.raises(ValueError, match="designs failed and failed='error'"):
        sobol_analysis(LINEAR_BOX, 256, failed="error", evaluate=ev)


def test_sobol_invalid_samples_are_not_simulated():
    """c4 > l4 breaks a design rule: such samples count as failed, with the penalty cost."""
    box = Box(("l4", "c4"), (0.3, 0.1), (0.9, 0.8))
    seen = []

    def evaluate(columns, base_settings, config, chunk):
        assert np.all(columns["c4"] <= columns["l4"])
        seen.append(len(columns["l4"]))
        ev = _fake_evaluate()
        cols = {"l3": np.full(len(columns["l4"]), 1.0), "c4": columns["c4"],
                "k": np.full(len(columns["l4"]), 5.0)}
        frame = ev(cols, base_settings, config, chunk).drop(columns=["l3", "k"])
        frame["l4"] = columns["l4"]
        frame["valid"] = True
        return frame

    res, frame = sobol_analysis(box, 64, outputs=["cost", "stride"], evaluate=evaluate,
                                num_resamples=20)
    invalid = (frame["c4"] > frame["l4"]).to_numpy()
    assert invalid.any() and seen == [int((~invalid).sum())]
    np.testing.assert_array_equal(frame["invalid"], invalid)
    assert res.failure_counts["invalid"] == invalid.sum() == res.n_failed
    assert (frame.loc[invalid, "cost"] == Config(contact="lenient").failure_penalty).all()
    assert frame.loc[invalid, "stride"].isna().all()
    assert res.indices["stride"].blocks_used == (~invalid.reshape(64, 4).any(axis=1)).sum()
    assert res.indices["failed"].ST[1] > 0.1  # c4 drives invalidity as much as l4
    # a margin under the penalty policy (the report's): the blocks of simulated designs
    # count (it was skipped whole, "non-finite values", for one such sample)
    margins, _ = sobol_analysis(box, 64, outputs=["margin_time"], failed="penalty",
                                evaluate=evaluate, num_resamples=20)
    assert "margin_time" in margins.indices and not margins.skipped
    simulated = ~invalid.reshape(64, 4).any(axis=1)
    assert margins.indices["margin_time"].blocks_used == simulated.sum()
    assert not frame.loc[invalid, "valid"].any()  # not simulated: no valid step (NaN: True)


def test_a_rare_outcome_indicator_is_not_reliable():
    """Failures in a few blocks only: the 'failed' indicator's indices rest on those few
    (1 valid design in 96 gave S1 = ST = 0 +- 0 for every parameter, marked reliable)."""
    res, _ = sobol_analysis(LINEAR_BOX, 64, outputs=["cost"], num_resamples=20,
                            evaluate=_fake_evaluate(fail_above=0.97))
    failed = res.indices["failed"]
    assert 0 < failed.blocks_varying < MIN_BLOCKS and not failed.reliable
    assert res.indices["cost"].reliable


def test_sobol_input_validation():
    with pytest.raises(ValueError, match="power of two"):
        sobol_sample(LINEAR_BOX, 100)
    with pytest.raises(ValueError, match="seed"):
        sobol_sample(LINEAR_BOX, 8, seed=1.5)
    with pytest.raises(ValueError, match="empty or inverted"):
        Box(("l3",), (1.0,), (0.5,))
    with pytest.raises(ValueError, match="unknown design parameter 'zz'"):
        Box(("zz",), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="log-uniform range needs low > 0"):
        Box(("k",), (0.0,), (1.0,), (True,))
    with pytest.raises(ValueError, match=r"m4: the range \[-1, 1\] leaves the allowed range"):
        Box(("m4",), (-1.0,), (1.0,))
    frame = _fake_evaluate()(LINEAR_BOX.to_params(sobol_sample(LINEAR_BOX, 8)), {},
                             Config(contact="lenient"), 40)
    with pytest.raises(ValueError, match="do not match n = 16"):
        sobol_indices(LINEAR_BOX, frame, 16)
    with pytest.raises(ValueError, match="failed = 'ignore' is invalid"):
        sobol_indices(LINEAR_BOX, frame, 8, failed="ignore")


def test_sobol_log_axis_samples_log_uniform():
    box = Box(("k",), (0.1,), (10.0,), (True,))
    cols = box.to_params(sobol_sample(box, 256))
    assert cols["k"].min() >= 0.1 and cols["k"].max() <= 10.0
    assert np.median(cols["k"]) == pytest.approx(1.0, rel=0.1)


def test_box_from_spec(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[settings]\nprecision = "f64"\ndt = 0.002\nm4 = 1.5\n[axes]\n'
                    'l3 = { start = 0.5, stop = 1.5, num = 5 }\n'
                    'c4 = { values = [0.3, 0.1, 0.7] }\n'
                    'k = { random = "log-uniform", low = 1.0, high = 10.0, n = 8, seed = 0 }\n'
                    'l4 = { values = [1.3] }\n'
                    '[sample]\nmethod = "sobol"\nn = 8\n[sample.params]\n'
                    'kp = { low = 50.0, high = 500.0, scale = "log" }\n')
    box, fixed, config = box_from_spec(spec)
    assert box.names == ("kp", "l3", "c4", "k")
    assert box.low == (50.0, 0.5, 0.1, 1.0) and box.high == (500.0, 1.5, 0.7, 10.0)
    assert box.log == (True, False, False, True)
    assert fixed == {"l4": 1.3, "m4": 1.5}
    assert config.dt == 0.002 and config.precision.value == "f64"
    with pytest.raises(ValueError, match="does not exist"):
        box_from_spec(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[axes]\nl3 = { start = 1.5, stop = 0.5, num = 3 }\n")
    with pytest.raises(ValueError, match="axes.l3: inverted range"):
        box_from_spec(bad)


def test_sobol_through_the_engine_and_cli(tmp_path, capsys):
    """n = 4 over (l3, l4, c4): 20 designs through the sweep engine, then the CLI."""
    box = Box(("l3", "l4", "c4"), (0.5, 1.25, 0.2), (0.7, 1.5, 0.5))
    res, frame = sobol_analysis(box, 4, config=LENIENT, outputs=["cost", "step_time"],
                                chunk=20)
    assert len(frame) == 20 and list(frame["design_id"]) == list(range(20))
    x = box.to_params(sobol_sample(box, 4))
    for name in box.names:
        np.testing.assert_allclose(frame[name], x[name])
    assert "cost" in res.indices and res.indices["cost"].S1.shape == (3,)
    spec = tmp_path / "box.toml"
    spec.write_text("[settings]\ncontact = \"lenient\"\n"
                    "[axes]\nl3 = { start = 0.5, stop = 0.7, num = 3 }\n"
                    "l4 = { values = [1.25, 1.5] }\nc4 = { values = [0.2, 0.5] }\n")
    out, csv = tmp_path / "sobol.png", tmp_path / "sobol.csv"
    assert main(["sensitivity", "sobol", str(spec), "--n", "4", "--chunk", "20", "--metrics",
                 "cost,step_time", "--json", "--out", str(out), "--csv", str(csv)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["n_designs"] == 20
    assert data["indices"]["cost"]["S1"]["l3"] == pytest.approx(res.indices["cost"].S1[0])
    table = pd.read_csv(csv)
    assert set(table["output"]) == set(res.indices)
    assert out.stat().st_size > 1000
    assert main(["sensitivity", "sobol", str(spec), "--n", "12"]) == 2
    assert "power of two" in capsys.readouterr().err


def test_sobol_figure_bars():
    res, _ = sobol_analysis(LINEAR_BOX, 64, outputs=["cost"], evaluate=_fake_evaluate(),
                            num_resamples=20)
    table = res.table()
    fig = sobol_figure(table)
    (ax,) = fig.axes
    s1 = [p.get_height() for p in ax.patches if p.get_gid() == "S1-cost"]
    st = [p.get_height() for p in ax.patches if p.get_gid() == "ST-cost"]
    np.testing.assert_allclose(s1, res.indices["cost"].S1)
    np.testing.assert_allclose(st, res.indices["cost"].ST)


def test_sobol_figure_labels_do_not_overlap():
    """The report's six axes, long names side by side, in a three-panel row."""
    import pandas as pd

    names = ["l3", "l4", "c4", "k", "shank_angle0_deg", "cg_offset"]
    table = pd.DataFrame([{"output": o, "param": p, "S1": 0.1, "S1_conf": 0.01, "ST": 0.2,
                           "ST_conf": 0.01} for o in ("failed", "cost", "step_time")
                          for p in names])
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = sobol_figure(table)
    renderer = FigureCanvasAgg(fig).get_renderer()
    fig.draw(renderer)
    for ax in fig.axes:
        boxes = [t.get_window_extent(renderer) for t in ax.get_xticklabels()]
        assert len(boxes) == len(names)
        for a, b in itertools.pairwise(boxes):
            assert not a.overlaps(b), (a, b)
