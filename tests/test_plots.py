"""Figures: files are written and the plotted data equal the results tables (not pixels)."""

from __future__ import annotations

import itertools

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.collections import PatchCollection, QuadMesh

from strider_jax import Config, design_from_columns, make_design, simulate
from strider_jax.physics.model import joint_positions
from strider_jax.plots._common import METRIC_UNITS, swept_axes
from strider_jax.plots.heatmap import heatmap_figure, reduce_grid
from strider_jax.plots.oat import foot_vertical_velocity, oat_figure, oat_rows
from strider_jax.plots.pairs import pairs_figure
from strider_jax.plots.step import step_animation, step_figure
from strider_jax.tables.frames import results_frame
from strider_jax.tables.kinematics import step_frames, trajectory_frame

L3 = (0.5, 1.0, 1.5)
L4 = (1.1, 1.3, 1.5)
C4 = (0.05, 0.42)
# Shared by every trajectory test (and the CLI's, which reads the default Config), so a
# whole-suite run compiles each batch shape once.
TRAJ_CONFIG = Config(contact="lenient", save_trajectory=True)


@pytest.fixture(scope="module")
def grid_frame() -> pd.DataFrame:
    """A 3 x 3 x 2 grid over (l3, l4, c4) run through the engine, with failures."""
    g = np.array(list(itertools.product(L3, L4, C4))).T
    design = design_from_columns({"l3": g[0], "l4": g[1], "c4": g[2]}, g.shape[1])
    frame = results_frame(design, simulate(design, Config(contact="lenient")).result)
    assert (frame["failure"] != "ok").any() and (frame["failure"] == "ok").any()
    return frame


@pytest.fixture(scope="module")
def oat_study(tmp_path_factory) -> tuple[pd.DataFrame, pd.DataFrame]:
    """One-at-a-time sweep of l4 with trajectories (failures below 1.2 m), run by the
    engine with the spec of tests/test_plots_cli.py (one kernel compile a suite)."""
    from strider_jax.sweep import load, load_trajectories, run_sweep

    root = tmp_path_factory.mktemp("oat")
    (root / "oat.toml").write_text(
        '[axes]\nl4 = { values = [1.0, 1.2, 1.3, 1.5] }\n[run]\nchunk = 4\n'
        '[output]\ntrajectories = true\n')
    run_sweep(root / "oat.toml", root / "out", quiet=True)
    return load(root / "out"), load_trajectories(root / "out")


@pytest.fixture(scope="module")
def one_step():
    design = make_design()
    return design, simulate(design, TRAJ_CONFIG)


def _mesh(ax) -> QuadMesh:
    meshes = [c for c in ax.collections if c.get_gid() == "heatmap-values"]
    assert len(meshes) == 1
    return meshes[0]


def test_metric_units_cover_every_metric():
    from strider_jax.core.names import METRIC_NAMES

    assert set(METRIC_NAMES) <= set(METRIC_UNITS)


def test_every_failure_code_has_a_distinct_style():
    from strider_jax import Failure
    from strider_jax.plots._common import FAILURE_STYLE

    codes = [f for f in Failure if f is not Failure.OK]
    assert set(codes) <= set(FAILURE_STYLE)
    styles = {(FAILURE_STYLE[f]["color"], FAILURE_STYLE[f]["hatch"]) for f in codes}
    assert len(styles) == len(codes)


def test_swept_axes_ignores_rod_inertias(grid_frame):
    assert swept_axes(grid_frame) == ["l3", "l4", "c4"]
    assert swept_axes(grid_frame, {"axes": ["c4", "l3"]}) == ["c4", "l3"]
    with pytest.raises(ValueError, match="swept axis 'zz'"):
        swept_axes(grid_frame, {"axes": ["zz"]})


def test_heatmap_min_equals_table(grid_frame, tmp_path):
    fig = heatmap_figure(grid_frame, "l3", "l4", metric="cost", colour="ok")
    out = tmp_path / "hm.png"
    fig.savefig(out)
    assert out.stat().st_size > 1000
    shown = _mesh(fig.axes[0]).get_array().reshape(len(L4), len(L3))
    ok = grid_frame[grid_frame["failure"] == "ok"]
    expect = ok.groupby(["l4", "l3"])["cost"].min().unstack("l3")
    expect = expect.reindex(index=list(L4), columns=list(L3)).to_numpy()
    np.testing.assert_array_equal(np.ma.filled(shown, np.nan), expect)
    assert isinstance(fig.axes[0].collections[0].norm, matplotlib.colors.LogNorm)
    # Failed cells: exactly the (l3, l4) cells without any ok design, hatched.
    all_failed = grid_frame.groupby(["l4", "l3"])["failure"].apply(lambda s: (s != "ok").all())
    n_failed_cells = int(all_failed.sum())
    assert n_failed_cells > 0
    patches = [c for c in fig.axes[0].collections if isinstance(c, PatchCollection)]
    assert sum(len(c.get_paths()) for c in patches) == n_failed_cells
    assert all(c.get_hatch() for c in patches)
    # The star sits on the lowest-cost ok design.
    best = ok.loc[ok["cost"].idxmin()]
    (star,) = [ln for ln in fig.axes[0].lines if ln.get_gid() == "best-design"]
    assert star.get_xdata()[0] == best["l3"] and star.get_ydata()[0] == best["l4"]
    assert fig.axes[1].get_ylabel().startswith("cost [-]")
    assert fig.axes[0].get_xlabel() == "l3 [m]"


def test_heatmap_slice_mean_and_best(grid_frame):
    g = reduce_grid(grid_frame, "l3", "c4", "max_clearance", "at:l4=1.3", colour="ok")
    rows = grid_frame[(grid_frame["l4"] == 1.3) & (grid_frame["failure"] == "ok")]
    for (l3, c4), v in rows.set_index(["l3", "c4"])["max_clearance"].items():
        assert g.value[C4.index(c4), L3.index(l3)] == v
    assert np.isnan(g.value).sum() == 6 - len(rows)
    mean = reduce_grid(grid_frame, "l3", "l4", "step_time", "mean", colour="ok")
    ok = grid_frame[grid_frame["failure"] == "ok"]
    exp = ok.groupby(["l4", "l3"])["step_time"].mean()
    for (l4, l3), v in exp.items():
        assert mean.value[L4.index(l4), L3.index(l3)] == pytest.approx(v, rel=1e-12)
    best = reduce_grid(grid_frame, "l3", "l4", "stride", "best", colour="ok")
    for (l4, l3), cell in ok.groupby(["l4", "l3"]):
        assert best.value[L4.index(l4), L3.index(l3)] == cell.loc[cell["cost"].idxmin(), "stride"]
    assert best.best.cost == ok["cost"].min()


def test_heatmap_colours_valid_designs_only(grid_frame):
    frame = grid_frame.assign(valid=grid_frame["failure"] == "ok")
    frame.loc[frame.index[frame["valid"]][::2], "valid"] = False
    g = reduce_grid(frame, "l3", "l4")
    good = frame[frame["valid"]]
    expect = good.groupby(["l4", "l3"])["cost"].min()
    for (l4, l3), v in expect.items():
        assert g.value[L4.index(l4), L3.index(l3)] == v
    assert np.isnan(g.value).sum() == len(L3) * len(L4) - len(expect)
    fig = heatmap_figure(frame, "l3", "l4")
    hatched = [c for c in fig.axes[0].collections if c.get_gid() == "invalid-steps"]
    assert sum(len(c.get_paths()) for c in hatched) == int(((g.n_ok > 0) & (g.n_valid == 0))
                                                          .sum())


def test_heatmap_failure_codes_are_the_modes(grid_frame):
    g = reduce_grid(grid_frame, "l3", "l4")
    for (l4, l3), cell in grid_frame.groupby(["l4", "l3"], observed=True):
        code = g.failure[L4.index(l4), L3.index(l3)]
        if (cell["failure"] == "ok").any():
            assert code == 0
        else:
            labels = cell["failure"].astype(str).value_counts()
            from strider_jax import Failure

            assert Failure(int(code)).label in labels[labels == labels.max()].index


def test_heatmap_marks_cells_without_designs(grid_frame):
    frame = grid_frame[~((grid_frame["l3"] == 1.0) & (grid_frame["l4"] == 1.5))]
    fig = heatmap_figure(frame, "l3", "l4")
    (empty,) = [c for c in fig.axes[0].collections if c.get_gid() == "empty-cells"]
    assert len(empty.get_paths()) == 1
    np.testing.assert_allclose(empty.get_paths()[0].vertices.min(axis=0), (0.75, 1.4))
    g = reduce_grid(frame, "l3", "l4")
    assert g.n_total[2, 1] == 0 and np.isnan(g.value[2, 1]) and not g.failed[2, 1]
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "no designs in cell" in labels


def test_heatmap_bins_sampled_axes():
    rng = np.random.default_rng(0)
    n = 400
    frame = pd.DataFrame({"design_id": np.arange(n), "l3": rng.uniform(0.5, 1.5, n),
                          "k": rng.uniform(1, 10, n), "cost": rng.uniform(0.1, 5, n),
                          "failure": pd.Categorical(["ok"] * n)})
    g = reduce_grid(frame, "l3", "k", bins=5)
    assert not g.x.levels and g.value.shape == (5, 5)
    ix = np.clip(np.searchsorted(g.x.edges, frame["l3"], side="right") - 1, 0, 4)
    iy = np.clip(np.searchsorted(g.y.edges, frame["k"], side="right") - 1, 0, 4)
    exp = frame.assign(ix=ix, iy=iy).groupby(["iy", "ix"])["cost"].min()
    for (j, i), v in exp.items():
        assert g.value[j, i] == v
    assert g.n_total.sum() == n


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"reduce": "median_of_medians"}, "reduce = 'median_of_medians' is invalid"),
    ({"reduce": "at:l4=1.25"}, "l4 = 1.25 is not a swept value"),
    ({"reduce": "at:l3=0.5"}, "plotted axis"),
    ({"reduce": "at:l4"}, "expected at:NAME=VALUE"),
    ({"metric": "speed_of_light"}, "metric 'speed_of_light'"),
    ({"y": "l3"}, "pick two different axes"),
])
def test_heatmap_bad_input(grid_frame, kwargs, match):
    args = {"x": "l3", "y": "c4", **kwargs}
    with pytest.raises(ValueError, match=match):
        heatmap_figure(grid_frame, **args)


def test_pairs_panels_equal_heatmaps(grid_frame, tmp_path):
    fig = pairs_figure(grid_frame, ["l3", "l4", "c4"], metric="cost")
    fig.savefig(tmp_path / "pairs.png")
    assert (tmp_path / "pairs.png").stat().st_size > 1000
    n = 3
    axes = ["l3", "l4", "c4"]
    for i, j in itertools.product(range(n), range(n)):
        ax = fig.axes[i * n + j]
        if j > i:
            assert not ax.axison
        elif i == j:
            (line,) = [ln for ln in ax.lines if ln.get_gid() == f"profile-{axes[i]}"]
            from strider_jax.tables.masks import valid_mask

            ok = grid_frame[(grid_frame["failure"] == "ok") & valid_mask(grid_frame)]
            exp = ok.groupby(axes[i])["cost"].min()  # pairs colour valid designs only
            levels = np.unique(grid_frame[axes[i]])
            np.testing.assert_array_equal(line.get_xdata(), levels)
            np.testing.assert_array_equal(line.get_ydata(), exp.reindex(levels).to_numpy())
        else:
            shown = np.ma.filled(_mesh(ax).get_array(), np.nan)
            ref = reduce_grid(grid_frame, axes[j], axes[i], "cost").value
            np.testing.assert_array_equal(shown.reshape(ref.shape), ref)


def test_oat_figure_data(oat_study, tmp_path):
    frame, traj = oat_study
    fig = oat_figure(frame, "l4", traj, n_curves=4)
    fig.savefig(tmp_path / "oat.png")
    assert (tmp_path / "oat.png").stat().st_size > 1000
    ax_y, ax_v = fig.axes[0], fig.axes[1]
    assert ax_y.get_ylabel() == "foot height y_F [m]"
    for did in frame["design_id"]:
        part = traj[traj["design_id"] == did]
        (cy,) = [ln for ln in ax_y.lines if ln.get_gid() == f"clearance-{did}"]
        np.testing.assert_array_equal(cy.get_xdata(), part["t"].to_numpy())
        np.testing.assert_array_equal(cy.get_ydata(), part["foot_y"].to_numpy())
        (cv,) = [ln for ln in ax_v.lines if ln.get_gid() == f"velocity-{did}"]
        lengths = frame.loc[frame["design_id"] == did, ["l1", "l2", "l3", "l4"]].to_numpy()[0]
        np.testing.assert_allclose(cv.get_ydata(), foot_vertical_velocity(part, lengths))
    # end-of-step values: the table's, NaN (a break) at failed designs
    ok = (frame["failure"] == "ok").to_numpy()
    assert 0 < ok.sum() < len(frame)
    end_axes = fig.axes[2:6]
    for ax, metric in zip(end_axes, ("max_clearance", "clearance_peak_time", "impact_vy",
                                     "step_time"), strict=True):
        (line,) = [ln for ln in ax.lines if ln.get_gid() == f"end-{metric}"]
        np.testing.assert_array_equal(line.get_xdata(), frame["l4"].to_numpy())
        y = np.asarray(line.get_ydata(), float)
        np.testing.assert_array_equal(y[ok], frame.loc[ok, metric].to_numpy())
        assert np.isnan(y[~ok]).all()
        marked = np.concatenate([ln.get_xdata() for ln in ax.lines
                                 if str(ln.get_gid()).startswith(f"failed-{metric}-")])
        np.testing.assert_array_equal(np.sort(marked), np.sort(frame.loc[~ok, "l4"]))
        # ok steps that are not valid are drawn hollow (they read as successful steps)
        invalid = ok & ~frame["valid"].to_numpy(bool)
        hollow = [ln for ln in ax.lines if ln.get_gid() == f"invalid-{metric}"]
        assert invalid.any() and len(hollow) == 1  # the paper's design: ok, not valid
        np.testing.assert_array_equal(hollow[0].get_xdata(), frame.loc[invalid, "l4"])


def test_foot_velocity_matches_finite_difference(oat_study):
    frame, traj = oat_study
    did = int(frame.loc[frame["failure"] == "ok", "design_id"].iloc[0])
    part = traj[traj["design_id"] == did]
    lengths = frame.loc[frame["design_id"] == did, ["l1", "l2", "l3", "l4"]].to_numpy()[0]
    v = foot_vertical_velocity(part, lengths)[1:-2]
    fd = np.gradient(part["foot_y"].to_numpy(), part["t"].to_numpy())[1:-2]
    np.testing.assert_allclose(v, fd, atol=2e-3)


def test_oat_rows_holds_other_axes(grid_frame):
    rows = oat_rows(grid_frame, "l3", at={"l4": 1.5, "c4": 0.42})
    assert list(rows["l3"]) == list(L3)
    assert (rows["l4"] == 1.5).all() and (rows["c4"] == 0.42).all()
    ok = grid_frame[grid_frame["failure"] == "ok"]
    best = ok.loc[ok["cost"].idxmin()]
    rows = oat_rows(grid_frame, "c4")
    assert (rows["l3"] == best["l3"]).all() and (rows["l4"] == best["l4"]).all()
    # the line runs through the best design by the ranking rule: a valid step first
    frame = grid_frame.assign(valid=False)
    worse = ok.loc[ok["cost"].idxmax()]
    assert (worse["l3"], worse["l4"]) != (best["l3"], best["l4"])
    frame.loc[frame["design_id"] == worse["design_id"], "valid"] = True
    rows = oat_rows(frame, "c4")
    assert (rows["l3"] == worse["l3"]).all() and (rows["l4"] == worse["l4"]).all()
    with pytest.raises(ValueError, match="not a swept value"):
        oat_rows(grid_frame, "l3", at={"l4": 1.2})
    with pytest.raises(ValueError, match="k is not a swept axis of this study besides l3"):
        oat_rows(grid_frame, "l3", at={"k": 5.0})
    sampled = grid_frame.assign(l4=np.linspace(1.0, 1.5, len(grid_frame)))  # no grid
    with pytest.raises(ValueError, match="1 design of the study lies on the line of l3"):
        oat_rows(sampled, "l3")


def test_oat_without_trajectories(grid_frame):
    fig = oat_figure(grid_frame, "l3")
    assert any("no trajectories" in t.get_text() for t in fig.axes[0].texts)


def test_trajectory_frame_matches_kinematics_and_sweep_layout(one_step):
    import jax

    from strider_jax.sweep import TRAJECTORY_COLUMNS

    design, sol = one_step
    batch = jax.tree.map(lambda x: x[None], (design, sol))
    traj = trajectory_frame(*batch, design_id=[7])
    assert tuple(traj.columns) == tuple(TRAJECTORY_COLUMNS)
    assert (traj["design_id"] == 7).all()
    n = int(np.asarray(sol.trajectory.valid).sum())
    assert len(traj) == n
    q = traj[["q1", "q2", "q3", "q4"]].to_numpy()
    pts = np.stack([np.asarray(joint_positions(design, qi)) for qi in q[::50]])
    np.testing.assert_allclose(traj[["foot_x", "foot_y"]].to_numpy()[::50], pts[:, 4],
                               atol=1e-12)
    assert traj["t"].iloc[-1] == pytest.approx(float(sol.result.step_time), abs=1e-12)


def test_sweep_trajectories_end_at_touchdown(oat_study):
    frame, traj = oat_study
    for _, row in frame[frame["failure"] == "ok"].iterrows():
        part = traj[traj["design_id"] == row["design_id"]]
        assert part["t"].iloc[-1] == pytest.approx(row["step_time"], abs=1e-12)
        assert abs(part["foot_y"].iloc[-1]) < 1e-9


def test_step_figure_data(one_step, tmp_path):
    design, sol = one_step
    fig = step_figure(step_frames(design, sol))
    fig.savefig(tmp_path / "step.png")
    assert (tmp_path / "step.png").stat().st_size > 1000
    frames = step_frames(design, sol)
    strobes = [ln for ln in fig.axes[0].lines if str(ln.get_gid()).startswith("strobe-")]
    t_end = float(sol.result.step_time)
    assert len(strobes) == int(np.ceil(t_end / 0.1)) + 1
    for ln in strobes:
        i = int(ln.get_gid().split("-")[1])
        pts = np.asarray(joint_positions(design, sol.trajectory.q[i]))
        np.testing.assert_allclose(ln.get_xdata(), pts[:, 0], atol=1e-12)
        np.testing.assert_allclose(ln.get_ydata(), pts[:, 1], atol=1e-12)
    times = sorted(frames.t[int(ln.get_gid().split("-")[1])] for ln in strobes)
    np.testing.assert_allclose(times[:-1], np.arange(len(times) - 1) * 0.1, atol=1e-9)
    assert times[-1] == pytest.approx(t_end, abs=1e-12)
    (foot,) = [ln for ln in fig.axes[2].lines if ln.get_gid() == "foot-height"]
    assert np.max(foot.get_ydata()) == pytest.approx(float(sol.result.max_clearance), abs=1e-5)
    (shank,) = [ln for ln in fig.axes[1].lines if ln.get_gid() == "angle-3"]
    np.testing.assert_allclose(shank.get_ydata(), np.rad2deg(frames.q[:, 3]))
    assert fig.axes[0].get_xlabel() == "x [m]" and fig.axes[2].get_ylabel() == "foot height [m]"


def test_step_animation_writes_gif(one_step, tmp_path):
    from PIL import Image

    design, sol = one_step
    path = step_animation(step_frames(design, sol), tmp_path / "step.gif", frame_dt=0.05,
                          fps=10)
    with Image.open(path) as im:
        assert im.n_frames == int(np.ceil(float(sol.result.step_time) / 0.05)) + 1


def test_step_needs_a_trajectory(one_step):
    design, sol = one_step
    from strider_jax import Solution

    with pytest.raises(ValueError, match="save_trajectory=True"):
        step_frames(design, Solution(result=sol.result, trajectory=None))
    with pytest.raises(ValueError, match="interval"):
        step_figure(step_frames(design, sol), interval=0.0)
    with pytest.raises(ValueError, match="fps"):
        step_animation(step_frames(design, sol), "x.gif", fps=0)


def test_heatmap_of_a_sobol_sample_outlines_the_valid_region():
    from scipy.stats import qmc

    from strider_jax.plots.heatmap import valid_outline

    n = 512  # a 5-D Sobol sample over the default spec's axes, with made-up results
    u = qmc.Sobol(5, seed=0).random(n)
    lo, hi = np.array([0.5, 0.8, 0.1, 1.0, -20.0]), np.array([1.5, 1.5, 0.75, 10.0, 0.0])
    x = lo + u * (hi - lo)
    frame = pd.DataFrame(dict(zip(["l3", "l4", "c4", "k", "shank_angle0_deg"], x.T,
                                  strict=True)))
    frame.insert(0, "design_id", np.arange(n))
    valid = (x[:, 0] < 1.0) & (x[:, 4] < -10.0)
    frame["cost"] = 1.0 + x[:, 0] + 0.01 * x[:, 3]
    frame["p_valid"] = np.where(valid, 1.0 - x[:, 0] / 2, 0.0)
    frame["valid"] = valid
    frame["failure"] = pd.Categorical(["ok"] * n)
    g = reduce_grid(frame, "l3", "shank_angle0_deg", "p_valid", "max", bins=10)
    assert not g.x.levels and not g.y.levels and g.value.shape == (10, 10)
    assert g.n_valid.sum() == valid.sum() and g.n_total.sum() == n
    best = frame[valid].loc[frame[valid]["cost"].idxmin()]
    assert g.best.valid and g.best.design_id == int(best["design_id"])
    # the outline encloses exactly the cells with a valid design: l3 < 1, shank < -10
    seg = valid_outline(g)
    assert len(seg) > 0
    assert seg[..., 0].max() <= g.x.edges[np.searchsorted(g.x.edges, 1.0)] + 1e-12
    assert seg[..., 1].max() <= g.y.edges[np.searchsorted(g.y.edges, -10.0)] + 1e-12
    fig = heatmap_figure(frame, "l3", "shank_angle0_deg", "p_valid", "max", bins=10)
    (outline,) = [c for c in fig.axes[0].collections if c.get_gid() == "valid-outline"]
    assert len(outline.get_segments()) == len(seg)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert any(t.startswith("best valid:") for t in labels)
    assert "(binned)" in fig.axes[0].get_xlabel()


def test_plots_import_neither_jax_nor_the_simulation():
    """No plots module imports JAX or a module that computes with it (the model, the
    integrator, the simulation, the kinematics tables), outside ``TYPE_CHECKING``."""
    import ast
    import pkgutil
    from pathlib import Path

    import strider_jax.plots

    banned = ("jax", "strider_jax.physics.model", "strider_jax.physics.simulate",
              "strider_jax.physics.integrate", "strider_jax.physics.contact",
              "strider_jax.tables.kinematics", "strider_jax.analysis.robustness",
              "strider_jax.physics.metrics", "strider_jax.analysis.sensitivity",
              "strider_jax.sweep")
    folder = Path(strider_jax.plots.__file__).parent
    for info in pkgutil.iter_modules([str(folder)]):
        tree = ast.parse((folder / f"{info.name}.py").read_text())
        guarded = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                   and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
        for node in ast.walk(tree):
            if id(node) in guarded or not isinstance(node, ast.Import | ast.ImportFrom):
                continue
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""])
            for name in names:
                assert not any(name == b or name.startswith(b + ".") for b in banned), (
                    f"plots/{info.name}.py imports {name}")


def test_axes_of_one_value_and_inf_values_and_categories():
    """A manifest axis left with one value is not a swept axis; a design at an axis value of
    inf (a limit that is off) is in no cell, and counted; ``failure`` and ``valid`` are not
    plottable metrics (review of 2026-12-25)."""
    frame = pd.DataFrame({
        "design_id": np.arange(6), "l3": [0.5] * 6,
        "tau_max_flexure": [5.0, 5.0, 8.0, 8.0, np.inf, np.inf],
        "shank_angle0_deg": [-14.0, -12.0] * 3, "cost": [3.0, 4.0, 5.0, 6.0, 1.0, 2.0],
        "valid": [True] * 6, "failure": ["ok"] * 6})
    assert swept_axes(frame, {"axes": ["l3", "tau_max_flexure", "shank_angle0_deg"]}) == [
        "tau_max_flexure", "shank_angle0_deg"]
    grid = reduce_grid(frame, "tau_max_flexure", "shank_angle0_deg")
    assert grid.off_axis == 2 and grid.x.centers.tolist() == [5.0, 8.0]
    np.testing.assert_array_equal(grid.value, [[3.0, 5.0], [4.0, 6.0]])  # not the inf rows'
    with pytest.raises(ValueError, match="non-finite tau_max_flexure"):
        reduce_grid(frame.assign(tau_max_flexure=[np.inf, -np.inf] * 3), "tau_max_flexure",
                    "shank_angle0_deg")
    for metric in ("failure", "valid"):
        with pytest.raises(ValueError, match=f"metric '{metric}' is not a numeric column"):
            reduce_grid(frame, "tau_max_flexure", "shank_angle0_deg", metric=metric)
