"""``strider plot ...`` end to end on a results directory in the sweep engine's layout.

The directory is read through ``strider_jax.sweep.load``/``load_manifest``/
``load_trajectories``; here a stand-in module with those three functions serves a table
made by ``results_frame`` over a ``simulate`` batch, so these tests exercise the CLI's
wiring whether or not the sweep engine is installed.
"""

from __future__ import annotations

import itertools
import json
import sys
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from strider_jax import Config, design_from_columns, simulate
from strider_jax.cli import main
from strider_jax.plots.step import trajectory_frame
from strider_jax.table import results_frame


def _write_dir(path: Path, frame: pd.DataFrame, axes: list[str],
               traj: pd.DataFrame | None) -> Path:
    path.mkdir()
    frame.to_parquet(path / "results.parquet")
    (path / "manifest.json").write_text(json.dumps({"axes": axes, "t_max": 1.0}))
    if traj is not None:
        traj.to_parquet(path / "trajectories.parquet")
    return path


def _fake_sweep() -> types.ModuleType:
    mod = types.ModuleType("strider_jax.sweep")

    def load(d):
        return pd.read_parquet(Path(d) / "results.parquet")

    def load_manifest(d):
        return json.loads((Path(d) / "manifest.json").read_text())

    def load_trajectories(d):
        p = Path(d) / "trajectories.parquet"
        if not p.exists():
            raise FileNotFoundError(p)
        return pd.read_parquet(p)

    mod.load, mod.load_manifest, mod.load_trajectories = load, load_manifest, load_trajectories
    return mod


@pytest.fixture()
def fake_sweep(monkeypatch):
    monkeypatch.setitem(sys.modules, "strider_jax.sweep", _fake_sweep())
    import strider_jax

    monkeypatch.setattr(strider_jax, "sweep", sys.modules["strider_jax.sweep"], raising=False)


@pytest.fixture(scope="module")
def grid_dir(tmp_path_factory) -> Path:
    # Same batch shapes as tests/test_plots.py, so a whole-suite run compiles once.
    g = np.array(list(itertools.product((0.5, 1.0, 1.5), (1.2, 1.3, 1.5), (0.2, 0.42)))).T
    design = design_from_columns({"l3": g[0], "l4": g[1], "c4": g[2]}, g.shape[1])
    frame = results_frame(design, simulate(design).result)
    return _write_dir(tmp_path_factory.mktemp("sweeps") / "grid", frame, ["l3", "l4", "c4"],
                      None)


@pytest.fixture(scope="module")
def oat_dir(tmp_path_factory) -> Path:
    values = np.linspace(0.1, 0.7, 4)
    design = design_from_columns({"c4": values}, len(values))
    sol = simulate(design, Config(save_trajectory=True, t_max=1.0))
    return _write_dir(tmp_path_factory.mktemp("sweeps") / "oat_c4",
                      results_frame(design, sol.result), ["c4"], trajectory_frame(design, sol))


def test_plot_heatmap_and_pairs(fake_sweep, grid_dir, tmp_path, capsys):
    out = tmp_path / "figs" / "hm.png"
    assert main(["plot", "heatmap", str(grid_dir), "--x", "l3", "--y", "l4", "--metric",
                 "max_clearance", "--reduce", "at:c4=0.42", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    out2 = tmp_path / "pairs.png"
    assert main(["plot", "pairs", str(grid_dir), "--out", str(out2)]) == 0
    assert out2.stat().st_size > 1000
    assert "wrote" in capsys.readouterr().out


def test_plot_oat_uses_stored_trajectories(fake_sweep, oat_dir, tmp_path, capsys):
    out = tmp_path / "oat.png"
    assert main(["plot", "oat", str(oat_dir), "--param", "c4", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000
    assert "simulating" not in capsys.readouterr().out


def test_plot_oat_simulates_missing_trajectories(fake_sweep, grid_dir, tmp_path, capsys):
    out = tmp_path / "oat.png"
    assert main(["plot", "oat", str(grid_dir), "--param", "l4", "--at", "c4=0.2",
                 "--curves", "3", "--out", str(out)]) == 0
    assert "simulating 3 designs again" in capsys.readouterr().out
    assert out.stat().st_size > 1000


def test_plot_step_png_and_gif(tmp_path):
    out, gif = tmp_path / "step.png", tmp_path / "step.gif"
    assert main(["plot", "step", "--set", "c4=0.3", "--set", "t_max=1", "--out", str(out),
                 "--gif", str(gif)]) == 0
    assert out.stat().st_size > 1000 and gif.stat().st_size > 1000


@pytest.mark.parametrize(("argv", "match"), [
    (["heatmap", "{dir}", "--x", "l3", "--y", "l4", "--metric", "nope"], "metric 'nope'"),
    (["heatmap", "{dir}", "--x", "l3", "--y", "k"], "axis 'k' is not swept"),
    (["heatmap", "/no/such/dir", "--x", "l3", "--y", "l4"], "does not exist"),
    (["oat", "{dir}", "--param", "l3", "--at", "l4=9"], "l4 = 9 is not a swept value"),
    (["step", "--set", "l4=-1"], "l4 = -1.0 is invalid"),
])
def test_plot_errors_exit_2(fake_sweep, grid_dir, tmp_path, capsys, argv, match):
    argv = [a.replace("{dir}", str(grid_dir)) for a in argv]
    assert main(["plot", *argv, "--out", str(tmp_path / "x.png")]) == 2
    assert match in capsys.readouterr().err
