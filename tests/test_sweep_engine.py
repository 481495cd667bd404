"""The sweep engine in this process: row counts, compile count, resume, failures, CLI.

Every sweep here uses the same Config (t_max = 0.8 s), swept names (k, l3) and chunk (8),
so they all share one compiled kernel (plus one with trajectories).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from strider_jax import METRIC_NAMES, Config, Failure
from strider_jax.cli import main
from strider_jax.sweep import (
    evaluate,
    load,
    load_manifest,
    load_trajectories,
    parse_spec,
    run_sweep,
)
from strider_jax.sweep import store as results_mod
from strider_jax.tables.frames import FAILURE_DTYPE
from sweep_interrupts import sigint_after_first_chunk

HEAD = "[settings]\ncontact = \"lenient\"\nt_max = 0.8\n[run]\nchunk = 8\n"
L3 = "l3 = {{ start = 0.45, stop = 1.45, num = {} }}\n"
GRID = HEAD + "[axes]\nk = { values = [1.0, 5.0, 1e6] }\n" + L3.format(7)
CLEAN = HEAD + "[axes]\nk = { values = [1.0, 5.0] }\n" + L3.format(7)
LONG = HEAD + "[axes]\nk = { values = [1.0, 5.0] }\n" + L3.format(24)


@pytest.fixture(scope="module")
def grid(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    out = tmp_path_factory.mktemp("grid")
    summary = run_sweep(parse_spec(GRID), out, quiet=True)
    return out, summary


@pytest.fixture(scope="module")
def long_ref(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("long_ref")
    run_sweep(parse_spec(LONG), out, quiet=True)
    return load(out)


def test_grid_rows_ids_and_columns(grid: tuple[Path, object]) -> None:
    out, summary = grid
    df = load(out)
    assert len(df) == 21 and summary.rows == 21 and summary.complete
    assert df["design_id"].tolist() == list(range(21))
    assert df["failure"].dtype == FAILURE_DTYPE
    np.testing.assert_array_equal(df["k"], np.repeat([1.0, 5.0, 1e6], 7))
    np.testing.assert_allclose(df["l3"], np.tile(np.linspace(0.45, 1.45, 7), 3))
    assert (df["m4"] == 1.3).all()
    np.testing.assert_allclose(df["I3"], 0.75 * df["l3"] ** 2 / 12, rtol=1e-15)
    manifest = load_manifest(out)
    assert manifest["axes"] == ["k", "l3"] and manifest["n_chunks"] == 3
    assert manifest["status"] == "complete" and manifest["counts"]["rows"] == 21
    assert manifest["versions"]["jax"] and manifest["precision"] == "f64"
    assert (out / "spec.toml").read_text() == GRID
    assert sorted(p.name for p in (out / "chunks").iterdir()) == [
        f"chunk-{i:08d}.parquet" for i in range(3)]


def test_compiles_once_across_chunks(grid: tuple[Path, object]) -> None:
    _, summary = grid
    assert summary.n_chunks == 3 and summary.computed_chunks == 3  # last one padded 5 -> 8
    assert summary.compile_count == 1


def test_diverging_designs_do_not_touch_their_neighbours(grid: tuple[Path, object],
                                                         tmp_path: Path) -> None:
    df = load(grid[0])
    wild = df[df["k"] == 1e6]
    assert (wild["failure"] == Failure.DIVERGED.label).all()
    assert np.isfinite(wild[list(METRIC_NAMES)].to_numpy()).all()
    run_sweep(parse_spec(CLEAN), tmp_path, quiet=True)
    clean = load(tmp_path)
    tame = df[df["k"] != 1e6].reset_index(drop=True)
    pd.testing.assert_frame_equal(tame.drop(columns="design_id"),
                                  clean.drop(columns="design_id"), check_exact=True)


def test_evaluate_matches_the_sweep(grid: tuple[Path, object]) -> None:
    df = load(grid[0])
    rows = df.iloc[[3, 17, 9, 0, 20, 11, 5, 8, 2, 13]]
    got = evaluate({"k": rows["k"].to_numpy(), "l3": rows["l3"].to_numpy()}, {},
                   Config(contact="lenient", t_max=0.8), chunk=8,
                   design_id=rows["design_id"].to_numpy())
    pd.testing.assert_frame_equal(got, rows.reset_index(drop=True), check_exact=True)


def test_evaluate_skips_or_names_invalid_designs() -> None:
    cols = {"k": np.full(9, 5.0), "l3": np.array([0.5, 0.05, 0.6, -1, 0.7, 0.8, 0.9, 1.0, 1.1])}
    with pytest.raises(ValueError, match=r"design 1 is invalid \(c3 > l3\)"):
        evaluate(cols, {}, Config(contact="lenient", t_max=0.8), chunk=8)
    got = evaluate(cols, {}, Config(contact="lenient", t_max=0.8), chunk=8, invalid="skip")
    assert got["design_id"].tolist() == [0, 2, 4, 5, 6, 7, 8]
    with pytest.raises(ValueError, match="unknown design parameter 'l9'"):
        evaluate({"l9": [1.0]}, {}, Config(contact="lenient", t_max=0.8))


def test_sampled_specs_row_counts(tmp_path: Path) -> None:
    sobol = HEAD + ('[sample]\nmethod = "sobol"\nn = 12\nseed = 4\n[sample.params]\n'
                    "k = [1.0, 10.0]\nl3 = [0.5, 1.5]\n")
    rand = HEAD + ('[axes]\nk = { random = "log-uniform", low = 1.0, high = 10.0, n = 3, '
                   'seed = 5 }\nl3 = { random = "uniform", low = 0.5, high = 1.5, n = 3 }\n')
    for name, text, n in (("sobol", sobol, 12), ("random", rand, 9)):
        spec = parse_spec(text)
        summary = run_sweep(spec, tmp_path / name, quiet=True)
        df = load(tmp_path / name)
        assert len(df) == n and df["design_id"].is_unique
        assert df["design_id"].tolist() == list(range(n))
        want = spec.space.columns(0, n)
        np.testing.assert_array_equal(df["k"], want["k"])
        assert summary.compile_count == 1


def test_skip_leaves_invalid_ids_out(tmp_path: Path) -> None:
    text = ('[settings]\ncontact = "lenient"\nt_max = 0.8\n[run]\nchunk = 8\ninvalid = "skip"\n'
            "[axes]\nk = [5.0]\nl3 = [0.05, 0.5, 1.0]\n")
    summary = run_sweep(parse_spec(text), tmp_path, quiet=True)
    assert load(tmp_path)["design_id"].tolist() == [1, 2]
    assert summary.invalid == 1 and summary.invalid_by == {"c3 > l3": 1}
    assert load_manifest(tmp_path)["counts"]["invalid"] == 1


def test_ctrl_c_stops_after_chunks_in_flight_and_resumes(
        tmp_path: Path, long_ref: pd.DataFrame, monkeypatch: pytest.MonkeyPatch) -> None:
    with sigint_after_first_chunk(monkeypatch):
        first = run_sweep(parse_spec(LONG), tmp_path, quiet=True)
    assert first.interrupted and not first.complete
    assert 1 <= first.chunks_done < first.n_chunks
    assert load_manifest(tmp_path)["status"] == "incomplete"
    second = run_sweep(parse_spec(LONG), tmp_path, quiet=True)
    assert second.complete and second.computed_chunks == first.n_chunks - first.chunks_done
    pd.testing.assert_frame_equal(load(tmp_path), long_ref, check_exact=True)


def test_resume_of_a_finished_sweep_computes_nothing(grid: tuple[Path, object]) -> None:
    again = run_sweep(parse_spec(GRID), grid[0], quiet=True)
    assert again.computed_chunks == 0 and again.complete and again.rows == 21


def test_trajectories_kept_and_best(tmp_path: Path) -> None:
    text = HEAD + "[axes]\nk = [5.0]\nl3 = [0.5, 0.9]\n[output]\ntrajectories = true\n"
    run_sweep(parse_spec(text), tmp_path / "all", quiet=True)
    df, traj = load(tmp_path / "all"), load_trajectories(tmp_path / "all")
    assert list(traj.columns) == list(results_mod.TRAJECTORY_COLUMNS)
    assert sorted(traj["design_id"].unique()) == [0, 1]
    for _, row in df.iterrows():
        t = traj[traj["design_id"] == row["design_id"]]
        assert t["t"].iloc[0] == 0.0 and t["t"].is_monotonic_increasing
        assert t["t"].iloc[-1] == pytest.approx(row["step_time"], abs=1e-12)
        if row["failure"] == "ok":
            assert abs(t["foot_y"].iloc[-1]) < 1e-9
            assert t["foot_x"].iloc[-1] == pytest.approx(row["end_spacing"], abs=1e-12)
    best = CLEAN + "[output]\nbest = 3\n"
    run_sweep(parse_spec(best), tmp_path / "best", quiet=True)
    kept = load_trajectories(tmp_path / "best")
    rows = load(tmp_path / "best")
    ok = rows[rows["failure"] == "ok"].nsmallest(3, "cost")
    assert sorted(kept["design_id"].unique()) == sorted(ok["design_id"])
    run_sweep(parse_spec(CLEAN), tmp_path / "plain", quiet=True)
    with pytest.raises(ValueError, match="holds no trajectories"):
        load_trajectories(tmp_path / "plain")


def test_liftoff_trajectories_keep_the_ground_force(tmp_path: Path) -> None:
    """contact = "liftoff": the kept trajectories add the ground force and contact phase,
    the normal force non-negative on the ground and zero in the air, lift-off where the
    phase turns FREE."""
    from strider_jax.physics.contact import Phase

    text = ('[settings]\ncontact = "liftoff"\n[run]\nchunk = 4\n[axes]\n'
            "mu = [0.0, 0.8]\n[output]\ntrajectories = true\n")
    run_sweep(parse_spec(text), tmp_path / "lift", quiet=True)
    df, traj = load(tmp_path / "lift"), load_trajectories(tmp_path / "lift")
    assert list(traj.columns) == [*results_mod.TRAJECTORY_COLUMNS, *results_mod.CONTACT_COLUMNS]
    for _, row in df.iterrows():
        t = traj[traj["design_id"] == row["design_id"]]
        ground = t["contact_phase"] != int(Phase.FREE)
        assert ground.iloc[0] and (t["force_n"][ground] >= 0.0).all()
        assert (t[["force_t", "force_n"]][~ground] == 0.0).all().all()
        assert (t["foot_y"][ground].abs() < 1e-6).all()
        if row["failure"] == "ok":
            assert t["t"][~ground].iloc[0] == pytest.approx(row["liftoff_time"], abs=1e-12)


def test_refuses_other_spec_and_force_new(grid: tuple[Path, object], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    spec_a, spec_b = tmp_path / "a.toml", tmp_path / "b.toml"
    spec_a.write_text(CLEAN)
    spec_b.write_text(GRID)
    out = tmp_path / "res"
    assert main(["sweep", str(spec_a), "--out", str(out), "--quiet"]) == 0
    assert main(["sweep", str(spec_b), "--out", str(out), "--quiet"]) == 2
    assert "holds results of a different sweep" in capsys.readouterr().err
    assert main(["sweep", str(spec_b), "--out", str(out), "--force-new", "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rows"] == 21 and summary["complete"] and summary["compile_count"] == 1
    assert summary["failures"]["diverged"] == 7
    assert len(summary["best"]) == min(5, summary["failures"]["ok"]) > 0
    assert set(summary["best"][0]) >= {"design_id", "k", "l3", "cost", "cost_ratio"}
    stray = tmp_path / "stray"
    stray.mkdir()
    (stray / "notes.txt").write_text("mine")
    assert main(["sweep", str(spec_a), "--out", str(stray), "--quiet"]) == 2
    assert "is not a sweep results directory" in capsys.readouterr().err


def test_cli_top_and_info(grid: tuple[Path, object], capsys: pytest.CaptureFixture[str]) -> None:
    out = str(grid[0])
    df = load(out)
    assert main(["top", out, "-n", "3"]) == 0
    text = capsys.readouterr().out
    best = df[df["failure"] == "ok"].nsmallest(3, "cost")
    assert "best 3 by cost" in text and str(int(best["design_id"].iloc[0])) in text
    counted = f"{int(df['valid'].sum())} valid of {int((df['failure'] == 'ok').sum())} ok of 21"
    assert counted in text.splitlines()[0]
    summary = grid[1].format()
    assert counted in summary.splitlines()[0] and "total " in summary
    assert summary.count(" s") >= 2 and grid[1].total_s >= grid[1].elapsed_s > 0
    assert main(["top", out, "-n", "2", "--by", "max_clearance", "--desc", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["rows"]
    want = df[df["failure"] == "ok"].nlargest(2, "max_clearance")["design_id"].tolist()
    assert [r["design_id"] for r in rows] == want
    assert main(["top", out, "--by", "nope"]) == 2
    assert main(["info", out]) == 0
    text = capsys.readouterr().out
    assert "complete: 3/3 chunks" in text and "diverged 7" in text and counted in text
    assert "engine auto (ran: kernel)" in text  # the loop that ran, in the manifest too
    assert main(["info", out, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["counts"]["rows"] == 21 and info["runs"][0]["compile_count"] == 1
    assert info["runs"][0]["engine"] == "kernel"  # auto, many designs, a CPU
    assert info["manifest"]["engines"] == ["kernel"]
    assert set(info["manifest"]["versions"]) >= {"strider_jax_dirty", "scipy", "numba"}
    assert info["counts"]["valid"] == int(df["valid"].sum())
    assert info["provenance"]["strider_jax"] == info["runs"][0]["strider_jax"]
    assert info["manifest"]["versions"]["strider_jax_commit"] == info["runs"][0]["commit"]
    assert info["manifest"]["versions"]["strider_jax_source"] == info["runs"][0]["source"]


def test_bad_cli_arguments(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = tmp_path / "s.toml"
    spec.write_text(CLEAN)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--devices", "9"]) == 2
    assert "--devices = 9 is invalid" in capsys.readouterr().err
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--process-id", "1"]) == 2
    assert "need --distributed" in capsys.readouterr().err
    assert main(["sweep", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    assert "does not exist" in capsys.readouterr().err


def _readme_main_job() -> list[list[str]]:
    """The README's main-job line, split into its ``strider`` commands."""
    import re
    import shlex

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    line = re.search(r"## The main job.*?```bash\n(.*?)```", text, re.S).group(1).strip()
    commands = [shlex.split(part) for part in line.split("&&")]
    assert all(c[0] == "strider" for c in commands) and len(commands) >= 3
    return [c[1:] for c in commands]


def test_readme_main_job_runs_twice(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """The README's line, at the size of this file's sweeps (its spec and axes swapped for
    CLEAN's, which share the compiled kernel), runs again: the sweep resumes computing
    nothing, the plots rewrite their own figures, top prints the same answer. CLEAN has no
    valid step, so the front's commands answer that (exit 2) both times; their --force
    rewrite is tested in tests/test_front.py."""
    commands = _readme_main_job()
    (tmp_path / "sweeps").mkdir()
    for cmd in commands:
        if cmd[0] == "sweep":
            (tmp_path / cmd[1]).write_text(CLEAN)
    swap = {"--x": "l3", "--y": "k"}
    commands = [[swap.get(prev, arg) for prev, arg in zip(["", *c], c, strict=False)]
                for c in commands]
    monkeypatch.chdir(tmp_path)
    outputs = []
    for _ in range(2):
        text = ""
        for cmd in commands:
            rc = main(cmd)
            out, err = capsys.readouterr()
            text += out
            if "front" in cmd[:2]:  # this grid has no valid step: the front says so
                assert rc == 2 and "no valid design" in err, (cmd, err)
            else:
                assert rc == 0, (cmd, err)
        outputs.append(text)
    figures = [Path(c[c.index("--out") + 1]) for c in commands
               if c[0] == "plot" and "front" not in c[:2]]
    assert figures and all(f.stat().st_size > 1000 for f in figures)
    top_first, top_second = (o[o.rindex("valid of"):] for o in outputs)
    assert top_first == top_second
    assert "this run:" in outputs[0] and "this run:" not in outputs[1]  # nothing recomputed


def test_info_and_top_load_no_jax(grid: tuple[Path, object]) -> None:
    """``strider info`` and ``strider top`` read tables only: JAX is never imported."""
    import os
    import subprocess
    import sys

    code = ("import contextlib, io, json, sys\nfrom strider_jax.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
            f"    rc = [main(['info', {str(grid[0])!r}]), main(['top', {str(grid[0])!r}])]\n"
            "print(json.dumps([rc, 'jax' in sys.modules, out.getvalue()]))")
    src = Path(__file__).resolve().parents[1] / "src"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True, env={**os.environ, "PYTHONPATH": str(src)})
    rc, jax_loaded, text = json.loads(done.stdout.strip().splitlines()[-1])
    assert rc == [0, 0] and not jax_loaded
    assert "valid of" in text and "best" in text


def test_resume_by_other_code_is_said_and_recorded(grid: tuple[Path, object], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    """The spec hash does not cover the code: a resume by another source tree than wrote
    the chunks says so and records it in the manifest (``resumed_by``)."""
    import shutil

    out = tmp_path / "grid"
    shutil.copytree(grid[0], out)
    manifest = load_manifest(out)
    manifest["versions"]["strider_jax_source"] = "0" * 40
    (out / "manifest.json").write_text(json.dumps(manifest))
    again = run_sweep(parse_spec(GRID), out, quiet=False)
    assert again.computed_chunks == 0 and again.complete
    assert "with other code" in capsys.readouterr().err
    resumed = load_manifest(out)["resumed_by"]
    assert len(resumed) == 1 and resumed[0]["strider_jax_source"] != "0" * 40
    run_sweep(parse_spec(GRID), out, quiet=False)  # the same code again: nothing new
    assert "with other code" not in capsys.readouterr().err
    assert len(load_manifest(out)["resumed_by"]) == 1


def test_a_chunk_by_other_code_is_named_also_in_a_rebuilt_manifest(
        grid: tuple[Path, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Each chunk's record names the code that wrote it: a chunk copied in from other code
    (the manifest's own writer the same) is named on resume, also where the manifest was
    lost and is rebuilt (it was taken in silently)."""
    import shutil

    for lose_manifest in (False, True):
        out = tmp_path / f"grid{int(lose_manifest)}"
        shutil.copytree(grid[0], out)
        record = out / "records" / "chunk-00000001.json"
        assert json.loads(record.read_text())["strider_jax_source"]  # this code's tree
        record.write_text(json.dumps({**json.loads(record.read_text()),
                                      "strider_jax_source": "1" * 40}))
        if lose_manifest:
            (out / "manifest.json").unlink()
        capsys.readouterr()
        assert run_sweep(parse_spec(GRID), out, quiet=False).complete
        assert f"{'1' * 12}: chunk(s) 1" in capsys.readouterr().err
        assert load_manifest(out)["resumed_by"][-1]["other_code_chunks"] == {"1" * 40: [1]}


def test_a_chunk_changed_under_its_old_mtime_or_manifest_is_caught(
        grid: tuple[Path, object], tmp_path: Path) -> None:
    """The per-process memos of checksums and places: a byte changed in place with the file's
    mtime set back, and another sweep's manifest, are found in the same process."""
    import os
    import shutil

    out = tmp_path / "grid"
    shutil.copytree(grid[0], out)
    assert results_mod.verify_chunks(out) == {}
    other = {**load_manifest(out), "spec_hash": "f" * 64}
    assert "another sweep" in results_mod.verify_chunks(out, other)[0]
    path = out / "chunks" / "chunk-00000001.parquet"
    st = os.stat(path)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert "SHA-256" in results_mod.verify_chunks(out)[1]


def test_evaluate_of_no_designs_is_an_empty_table(grid: tuple[Path, object]) -> None:
    """No designs: the table of none, with the sweep's columns (it raised on a chunk of 0)."""
    got = evaluate({"k": np.zeros(0), "l3": np.zeros(0)}, {},
                   Config(contact="lenient", t_max=0.8), chunk=8)
    assert len(got) == 0 and list(got.columns) == list(load(grid[0]).columns)


INF_SPEC = ('[settings]\nprecision = "f64"\ncontact = "lenient"\nt_max = 0.3\n'
            'tau_max_flexure = inf\n[axes]\ntau_max_rotator = { values = [10.0, inf] }\n'
            '[run]\nchunk = 2\n')


def test_an_inf_value_is_strict_json_and_reads_back(tmp_path: Path) -> None:
    """Every JSON file of a results folder is strict JSON (a bare ``Infinity`` is not:
    ``jq`` read it as 1.8e308, other parsers refuse it); an inf setting and axis value come
    back as inf, in the manifest and in the table's constant and swept columns. (A chunk's
    own metadata, inside its Parquet file, stays Python's JSON: older versions read it.)"""
    out = tmp_path / "inf"
    assert run_sweep(parse_spec(INF_SPEC), out, quiet=True).complete

    def strict(text: str | bytes, where: Path) -> None:
        json.loads(text, parse_constant=lambda c: pytest.fail(f"{where}: {c}"))

    for path in out.rglob("*.json"):
        strict(path.read_text(), path)
    assert load_manifest(out)["spec"]["settings"]["tau_max_flexure"] == np.inf
    frame = load(out)
    assert sorted(frame["tau_max_rotator"]) == [10.0, np.inf]
    assert np.all(frame["tau_max_flexure"] == np.inf)
