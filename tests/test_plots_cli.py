"""``strider plot ...`` end to end on results directories written by the sweep engine."""

from __future__ import annotations

from pathlib import Path

import pytest

from strider_jax.cli import main
from strider_jax.sweep import load, load_trajectories, run_sweep

# Default settings and chunk 20 over (l3, l4, c4): the kernel tests/test_sensitivity.py's
# Sobol run uses too, so a whole-suite run compiles it once.
GRID_SPEC = """
[settings]
contact = "lenient"
[axes]
l3 = { values = [0.5, 1.0, 1.5] }
l4 = { values = [1.2, 1.3, 1.5] }
c4 = { values = [0.2, 0.42] }
[run]
chunk = 20
"""

OAT_SPEC = """
[settings]
contact = "lenient"
[axes]
l4 = { values = [1.0, 1.2, 1.3, 1.5] }
[run]
chunk = 4
[output]
trajectories = true
"""


def _sweep(tmp_path_factory, name: str, text: str) -> Path:
    root = tmp_path_factory.mktemp(name)
    spec = root / f"{name}.toml"
    spec.write_text(text)
    run_sweep(spec, root / "out", quiet=True)
    return root / "out"


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory) -> Path:
    return _sweep(tmp_path_factory, "grid", GRID_SPEC)


@pytest.fixture(scope="module")
def oat_dir(tmp_path_factory) -> Path:
    out = _sweep(tmp_path_factory, "oat_l4", OAT_SPEC)
    assert len(load_trajectories(out)) > 0 and len(load(out)) == 4
    return out


def test_plot_heatmap_and_pairs(grid_dir, tmp_path, capsys):
    out = tmp_path / "figs" / "hm.png"
    assert main(["plot", "heatmap", str(grid_dir), "--x", "l3", "--y", "l4", "--metric",
                 "max_clearance", "--reduce", "at:c4=0.42", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    out2 = tmp_path / "pairs.png"
    assert main(["plot", "pairs", str(grid_dir), "--out", str(out2)]) == 0
    assert out2.stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out


def test_heatmap_of_a_sweep_table_equals_the_table(grid_dir):
    from strider_jax.plots.heatmap import heatmap_figure

    frame = load(grid_dir)
    fig = heatmap_figure(frame, "l3", "c4", "step_time", "mean", colour="ok")  # old reduction
    (mesh,) = [c for c in fig.axes[0].collections if c.get_gid() == "heatmap-values"]
    ok = frame[frame["failure"] == "ok"]
    exp = ok.groupby(["c4", "l3"])["step_time"].mean().unstack("l3")
    exp = exp.reindex(index=[0.2, 0.42], columns=[0.5, 1.0, 1.5]).to_numpy()
    shown = mesh.get_array().filled(float("nan")).reshape(2, 3)
    assert shown == pytest.approx(exp, rel=1e-12, nan_ok=True)


def test_plot_oat_uses_stored_trajectories(oat_dir, tmp_path, capsys):
    out = tmp_path / "oat.png"
    assert main(["plot", "oat", str(oat_dir), "--param", "l4", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "simulating" not in capsys.readouterr().out


@pytest.mark.slow
def test_plot_oat_simulates_missing_trajectories(grid_dir, tmp_path, capsys):
    out = tmp_path / "oat.png"
    assert main(["plot", "oat", str(grid_dir), "--param", "l4", "--at", "c4=0.2",
                 "--curves", "3", "--out", str(out)]) == 0
    assert "simulating 3 designs again" in capsys.readouterr().out
    assert out.stat().st_size > 1000


def test_plot_step_png_and_gif(tmp_path):
    out, gif = tmp_path / "step.png", tmp_path / "step.gif"
    assert main(["plot", "step", "--set", "c4=0.3", "--out", str(out), "--gif", str(gif),
                 "--frame-dt", "0.1", "--fps", "5"]) == 0
    assert out.stat().st_size > 1000 and gif.stat().st_size > 1000


@pytest.mark.parametrize(("argv", "match"), [
    (["heatmap", "{dir}", "--x", "l3", "--y", "l4", "--metric", "nope"], "metric 'nope'"),
    (["heatmap", "{dir}", "--x", "l3", "--y", "k"], "axis 'k' is not swept"),
    (["heatmap", "/no/such/dir", "--x", "l3", "--y", "l4"], "does not exist"),
    (["heatmap", "{dir}", "--x", "l3", "--y", "c4", "--reduce", "at:l4=1.25"],
     "l4 = 1.25 is not a swept value"),
    (["oat", "{dir}", "--param", "l3", "--at", "l4=9"], "l4 = 9 is not a swept value"),
    (["step", "--set", "l4=-1"], "l4 = -1.0 is invalid"),
    (["step", "--gif", "x.gif", "--fps", "0"], "fps = 0 is invalid"),
])
def test_plot_errors_exit_2(grid_dir, tmp_path, capsys, argv, match):
    argv = [a.replace("{dir}", str(grid_dir)) for a in argv]
    assert main(["plot", *argv, "--out", str(tmp_path / "x.png")]) == 2
    assert match in capsys.readouterr().err


def test_repeated_reduce_fixings_merge() -> None:
    from strider_jax.cli.plot import reduce_text

    assert reduce_text(None) == "min" and reduce_text(["best"]) == "best"
    assert reduce_text(["at:c4=0.3", "at:k=10"]) == "at:c4=0.3,k=10"
    with pytest.raises(ValueError, match=r"--reduce is given 2 times \(min, at:k=10\)"):
        reduce_text(["min", "at:k=10"])
