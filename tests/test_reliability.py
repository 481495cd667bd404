"""The results store under damage and concurrent use; outputs that never overwrite; the
pure API's contract on bad input.

Every sweep here is :data:`sweep_interrupts.TINY` (8 designs, 3 chunks, t_max 0.3 s, f64,
lenient contact), so they share one compiled kernel.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import socket
from pathlib import Path

import jax
import numpy as np
import pandas as pd
import pytest

from strider_jax import METRIC_NAMES, Config, Failure, make_design, simulate, simulate_step
from strider_jax.cli import main
from strider_jax.core.design import stack_designs
from strider_jax.core.names import MARGIN_NAMES
from strider_jax.core.types import StepResult
from strider_jax.physics.metrics import FAILED_MARGIN
from strider_jax.sweep import (
    failure_counts,
    load,
    load_manifest,
    load_trajectories,
    parse_spec,
    run_sweep,
    top_designs,
)
from strider_jax.sweep.lock import LOCK_FILE, FolderInUse, holder, join_run, lock_folder
from strider_jax.sweep.output import claim_output
from strider_jax.sweep.results import completeness
from sweep_interrupts import TINY


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, pd.DataFrame]:
    out = tmp_path_factory.mktemp("tiny") / "ref"
    summary = run_sweep(parse_spec(TINY), out, quiet=True)
    assert summary.complete and summary.n_chunks == 3
    return out, load(out)


def copy_of(tiny: tuple[Path, pd.DataFrame], tmp_path: Path) -> Path:
    out = tmp_path / "sweep"
    shutil.copytree(tiny[0], out)
    return out


def chunk(out: Path, i: int) -> Path:
    return out / "chunks" / f"chunk-{i:08d}.parquet"


def test_manifest_records_every_chunk(tiny: tuple[Path, pd.DataFrame]) -> None:
    out, ref = tiny
    manifest = load_manifest(out)
    assert manifest["format"] == 3 and manifest["status"] == "complete"
    assert sorted(manifest["chunks"]) == ["0", "1", "2"]
    assert sum(r["rows"] for r in manifest["chunks"].values()) == len(ref) == 8
    for i, record in manifest["chunks"].items():
        data = chunk(out, int(i)).read_bytes()
        assert record["bytes"] == len(data)
        assert record["sha256"] == hashlib.sha256(data).hexdigest()
        assert json.loads((out / "records" / f"chunk-{int(i):08d}.json").read_text()) == record
    assert not (out / LOCK_FILE).exists()  # released and removed after the run


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete", "record"])
def test_damaged_chunk_is_named_everywhere_then_recomputed(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path, damage: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_of(tiny, tmp_path)
    path = chunk(out, 1)
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[:len(data) // 2])
    elif damage == "flip":
        path.write_bytes(data[:100] + bytes([data[100] ^ 0xFF]) + data[101:])
    elif damage == "delete":
        path.unlink()
    else:  # an unfinished sweep (no copy of the records in the manifest) loses a record
        (out / "records" / "chunk-00000001.json").write_text("{")
        assert len(load(out)) == 8  # the complete manifest's copy still verifies it
        manifest = load_manifest(out)
        del manifest["chunks"]
        (out / "manifest.json").write_text(json.dumps({**manifest, "status": "incomplete"}))
    for reader in (load, failure_counts, top_designs):
        with pytest.raises(ValueError, match="chunk-00000001.parquet") as err:
            reader(out)
        assert "strider sweep" in str(err.value)
    capsys.readouterr()
    for argv in (["info", str(out)], ["top", str(out)]):
        assert main(argv) == 2
        assert "chunk-00000001.parquet" in capsys.readouterr().err
    summary = run_sweep(parse_spec(TINY), out)
    assert "chunk-00000001.parquet" in capsys.readouterr().err
    assert summary.complete and summary.computed_chunks == 1
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)
    assert load_manifest(out)["chunks"] == load_manifest(tiny[0])["chunks"] | {
        "1": load_manifest(out)["chunks"]["1"]}
    assert load_manifest(out)["chunks"]["1"]["sha256"] == hashlib.sha256(data).hexdigest()


@pytest.mark.parametrize("damage", ["garbage", "empty", "keys", "deleted"])
def test_damaged_manifest_is_named_then_rebuilt(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path, damage: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_of(tiny, tmp_path)
    manifest = out / "manifest.json"
    if damage == "garbage":
        manifest.write_bytes(b"\x00\xff{not json")
    elif damage == "empty":
        manifest.write_text("")
    elif damage == "keys":
        manifest.write_text('{"name": "x"}')
    else:
        manifest.unlink()
    with pytest.raises(ValueError, match="manifest.json") as err:
        load(out)
    assert "strider sweep" in str(err.value)
    assert main(["info", str(out)]) == 2
    assert "manifest.json" in capsys.readouterr().err
    summary = run_sweep(parse_spec(TINY), out)
    assert "rebuilt it from the spec and 3 verified chunk(s)" in capsys.readouterr().err
    assert summary.complete and summary.computed_chunks == 0
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)
    assert load_manifest(out)["chunks"] == load_manifest(tiny[0])["chunks"]


def test_damaged_manifest_and_a_chunk_keep_the_good_chunks(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path) -> None:
    out = copy_of(tiny, tmp_path)
    (out / "manifest.json").write_text("[1, 2")
    chunk(out, 2).write_bytes(b"PAR1 not a parquet file")
    summary = run_sweep(parse_spec(TINY), out, quiet=True)
    assert summary.complete and summary.computed_chunks == 1
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)


def test_another_sweeps_spec_does_not_adopt_the_chunks(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path) -> None:
    out = copy_of(tiny, tmp_path)
    (out / "manifest.json").write_text("{")
    with pytest.raises(ValueError, match=r"manifest.json is missing or damaged and its chunk "
                                         r"files \(chunk-00000000.parquet, .*another sweep.*"
                                         "give that sweep's spec, or pass --force-new"):
        run_sweep(parse_spec(TINY.replace("num = 4", "num = 5")), out, quiet=True)


def test_a_locked_folder_is_refused_naming_the_holder(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_of(tiny, tmp_path)
    with lock_folder(out, "strider test-holder"):
        info = holder(out)
        assert info["pid"] == os.getpid() and info["host"] == socket.gethostname()
        with pytest.raises(FolderInUse, match=r"in use by this process .*test-holder"):
            run_sweep(parse_spec(TINY), out, quiet=True)
        spec = tmp_path / "tiny.toml"
        spec.write_text(TINY)
        assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
        assert "is in use by" in capsys.readouterr().err
        with pytest.raises(FolderInUse):
            lock_folder(out).acquire()
    assert holder(out) is None and not (out / LOCK_FILE).exists()
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)


def test_a_stale_lock_is_taken_over(tiny: tuple[Path, pd.DataFrame], tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_of(tiny, tmp_path)
    dead = {"pid": 2**22 + 12345, "host": socket.gethostname(), "started": "2020-01-01",
            "command": "strider sweep killed.toml", "token": 1}
    (out / LOCK_FILE).write_text(json.dumps(dead))
    (out / (LOCK_FILE + ".p1")).write_text(json.dumps({**dead, "process": 1}))
    assert holder(out) is None  # a record but no flock: stale
    summary = run_sweep(parse_spec(TINY), out)
    err = capsys.readouterr().err
    assert "took over the stale lock of process 4206649" in err and "killed.toml" in err
    assert summary.complete and not list(out.glob(LOCK_FILE + "*"))


def test_members_of_one_run_share_the_lock(tmp_path: Path) -> None:
    with lock_folder(tmp_path, "strider sweep --distributed") as main_lock:
        member = join_run(tmp_path, main_lock.token, 1)
        with pytest.raises(ValueError, match="not locked by process 0 of this run"):
            join_run(tmp_path, main_lock.token + 1, 2)
    # process 0 is done, member 1 still writes: a new run is refused
    with pytest.raises(FolderInUse, match="process 1 of a distributed run"):
        lock_folder(tmp_path).acquire()
    member.release()
    with lock_folder(tmp_path):
        pass


def test_lock_removes_the_folder_it_created_if_empty(tmp_path: Path) -> None:
    with lock_folder(tmp_path / "new"):
        assert (tmp_path / "new" / LOCK_FILE).is_file()
    assert not (tmp_path / "new").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="not a directory"):
        lock_folder(tmp_path / "file").acquire()


def test_claim_output_refuses_existing_outputs(tmp_path: Path) -> None:
    f = tmp_path / "a.png"
    assert claim_output(f) == f
    f.write_text("x")
    with pytest.raises(ValueError, match="already holds output.*--force") as err:
        claim_output(f)
    assert "--resume" not in str(err.value)
    assert claim_output(f, force=True) == f
    with pytest.raises(ValueError, match="--resume to continue"):
        claim_output(f, resumable=True)
    assert claim_output(f, resume=True) == f
    with pytest.raises(ValueError, match="exclude each other"):
        claim_output(f, force=True, resume=True)
    with pytest.raises(ValueError, match="is a directory"):
        claim_output(tmp_path)
    (tmp_path / "other.txt").write_text("x")
    assert claim_output(tmp_path, files=("refine.parquet",)) == tmp_path
    (tmp_path / "refine.parquet").write_text("x")
    with pytest.raises(ValueError, match="refine.parquet"):
        claim_output(tmp_path, files=("refine.parquet", "convergence.png"))
    with pytest.raises(ValueError, match="is not a directory"):
        claim_output(f, files=("refine.parquet",))


def test_cli_outputs_are_not_overwritten_without_force(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    out, _ = tiny
    refined = tmp_path / "refined"
    refined.mkdir()
    (refined / "refine.parquet").write_bytes(b"an earlier refinement")
    assert main(["refine", "--from", str(out), "--top", "1", "--out", str(refined)]) == 2
    assert "--force" in capsys.readouterr().err
    assert (refined / "refine.parquet").read_bytes() == b"an earlier refinement"
    png = tmp_path / "map.png"
    png.write_bytes(b"old")
    heatmap = ["plot", "heatmap", str(out), "--x", "k", "--y", "l3", "--out", str(png)]
    assert main(heatmap) == 2
    assert "already holds output" in capsys.readouterr().err and png.read_bytes() == b"old"
    assert main([*heatmap, "--force"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    html = tmp_path / "r.html"
    html.write_text("old")
    assert main(["report", str(out), "--out", str(html), "--sobol-n", "0",
                 "--paper-n", "0"]) == 2
    assert "--force" in capsys.readouterr().err and html.read_text() == "old"
    assert main(["crosscheck", "--plot", str(png)]) == 2
    assert "--plot" in capsys.readouterr().err


def test_simulate_rejects_a_bad_design_inside_a_batch_before_compiling() -> None:
    good = make_design(l3=0.9)
    for value, field in ((np.nan, "l3"), (-1.0, "l3"), (np.inf, "l3")):
        batch = stack_designs([good, good.set(field, value), good])
        with pytest.raises(ValueError, match=r"l3 = .* \(design 1\) is invalid"):
            simulate(batch, Config(t_max=0.3))
    batch = stack_designs([good, good.set("c4", 5.0)])
    with pytest.raises(ValueError, match="c4"):
        simulate(batch, Config(t_max=0.3))


_STEP = jax.jit(lambda l3, k: simulate_step(make_design(l3=0.9).set("l3", l3).set("k", k),
                                            Config(t_max=0.3)).result)


@pytest.mark.parametrize(("l3", "k"), [(np.nan, 1.0), (np.inf, 1.0), (0.9, np.nan),
                                       (0.9, np.inf)])
def test_non_finite_input_under_jit_gives_a_failure_code_and_finite_cost(l3: float,
                                                                         k: float) -> None:
    result = _STEP(l3, k)
    failure = Failure(int(result.failure))
    assert failure in (Failure.INFEASIBLE_START, Failure.DIVERGED)
    assert np.isfinite(float(result.cost))


@pytest.mark.parametrize(("l3", "k"), [(np.nan, 1.0), (np.inf, 1.0), (0.9, np.nan),
                                       (0.9, np.inf)])
def test_non_finite_input_under_jit_gives_no_nan_metric(l3: float, k: float) -> None:
    result = _STEP(l3, k)
    assert not [m for m in METRIC_NAMES if np.isnan(float(getattr(result, m)))]
    assert not [m for m in METRIC_NAMES if not np.isfinite(float(getattr(result, m)))]
    assert min(float(getattr(result, m)) for m in MARGIN_NAMES) <= -FAILED_MARGIN
    assert not bool(result.valid)


OTHER = (TINY.replace("values = [1.0, 5.0]", "values = [2.0, 6.0]")
         + "[output]\ntrajectories = true\n")
"""Another sweep of TINY's shape (same chunk size, other designs) keeping trajectories."""


@pytest.fixture(scope="module")
def other(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("other") / "other"
    assert run_sweep(parse_spec(OTHER), out, quiet=True).complete
    return out


@pytest.mark.parametrize("fault", ["foreign", "duplicate"])
def test_a_foreign_or_duplicated_chunk_is_named_then_recomputed(
        tiny: tuple[Path, pd.DataFrame], other: Path, tmp_path: Path, fault: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    """A chunk file with its (valid) record copied from another sweep, or from chunk 0 of
    this one, over chunk 1: every reader names it; resume recomputes exactly it."""
    out = copy_of(tiny, tmp_path)
    source = other if fault == "foreign" else out
    i = 1 if fault == "foreign" else 0
    shutil.copy(chunk(source, i), chunk(out, 1))
    shutil.copy(source / "records" / f"chunk-{i:08d}.json",
                out / "records" / "chunk-00000001.json")
    manifest = load_manifest(out)  # as a sweep would before finishing: no manifest copy
    del manifest["chunks"]
    (out / "manifest.json").write_text(json.dumps({**manifest, "status": "incomplete"}))
    why = "another sweep" if fault == "foreign" else "chunk 0"
    for reader in (load, failure_counts, top_designs):
        with pytest.raises(ValueError, match=f"chunk-00000001.parquet [^;]*{why}"):
            reader(out)
    capsys.readouterr()
    assert main(["top", str(out)]) == 2 and "chunk-00000001" in capsys.readouterr().err
    summary = run_sweep(parse_spec(TINY), out)
    assert "chunk-00000001.parquet" in capsys.readouterr().err
    assert summary.complete and summary.computed_chunks == 1
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)


def test_a_foreign_chunk_in_a_folder_without_its_manifest_is_set_aside(
        tiny: tuple[Path, pd.DataFrame], other: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """The manifest lost and another sweep's chunk among this one's: the manifest is rebuilt
    from the good chunks, the foreign one named, kept in damaged/ and recomputed, as with
    the manifest there (the resume refused, advising --force-new, which discards all)."""
    out = copy_of(tiny, tmp_path)
    shutil.copy(chunk(other, 1), chunk(out, 1))
    shutil.copy(other / "records" / "chunk-00000001.json",
                out / "records" / "chunk-00000001.json")
    (out / "manifest.json").unlink()
    capsys.readouterr()
    summary = run_sweep(parse_spec(TINY), out)
    assert "chunks/chunk-00000001.parquet belongs to another sweep" in capsys.readouterr().err
    assert summary.complete and summary.computed_chunks == 1
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)
    assert len(list((out / "damaged").glob("*/chunks/chunk-00000001.parquet"))) == 1


def test_trajectory_files_are_recorded_and_verified(
        other: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "other"
    shutil.copytree(other, out)
    good = load_trajectories(out)
    assert load_manifest(out)["trajectories"]["chunk-00000001.parquet"]["chunk"] == 1
    path = out / "trajectories" / "chunk-00000001.parquet"
    data = path.read_bytes()
    path.write_bytes(data[:200] + bytes([data[200] ^ 0x01]) + data[201:])
    with pytest.raises(ValueError, match="chunk-00000001.parquet .*SHA-256"):
        load_trajectories(out)
    capsys.readouterr()
    assert main(["info", str(out)]) == 2 and "chunk-00000001" in capsys.readouterr().err
    assert run_sweep(parse_spec(OTHER), out).computed_chunks == 1
    assert "chunk-00000001.parquet" in capsys.readouterr().err
    assert path.read_bytes() == data
    pd.testing.assert_frame_equal(load_trajectories(out), good, check_exact=True)
    path.unlink()
    with pytest.raises(ValueError, match="chunk-00000001.parquet is missing"):
        load_trajectories(out)


def test_top_report_plot_and_robust_say_partial_first(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = copy_of(tiny, tmp_path)
    manifest = load_manifest(out)
    del manifest["chunks"]
    (out / "manifest.json").write_text(json.dumps({**manifest, "status": "incomplete"}))
    chunk(out, 2).unlink()
    (out / "records" / "chunk-00000002.json").unlink()
    assert completeness(out).missing == (2,)
    line = "partial: 2 of 3 chunks (1 missing: chunk-00000002); best of what is there"
    assert main(["top", str(out)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line
    assert main(["top", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["missing_chunks"] == [2]
    assert completeness(tiny[0]).note() is None
    import strider_jax.report.page as page  # the page itself is test_report's

    monkeypatch.setattr(page, "build_report", lambda directory, path, *a, **k: path)
    assert main(["report", str(out), "--out", str(tmp_path / "r.html")]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line
    png = tmp_path / "hm.png"
    assert main(["plot", "heatmap", str(out), "--x", "l3", "--y", "k", "--out", str(png)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line and png.is_file()
    # strider robust (its simulations stubbed: the table of the designs it was handed)
    import strider_jax.analysis.robustness as robustness

    monkeypatch.setattr(robustness, "robust_designs",
                        lambda frame, *a, **k: frame.head(1).copy())
    attrs = robustness.robust_designs_of_sweep(out, top=1, samples=2).attrs
    assert list(attrs)[:3] == ["partial", "note", "missing_chunks"]
    assert attrs["partial"] and attrs["note"] == line and attrs["missing_chunks"] == [2]
    assert not robustness.robust_designs_of_sweep(tiny[0], top=1, samples=2).attrs["partial"]


_WALK = r'''
import argparse, contextlib, io, json, re, sys
from pathlib import Path
from strider_jax.cli import build_parser, main
from strider_jax.cli._common import output_options

OUTPUT_FLAGS = {"--out", "--plot", "--animate", "--gif", "--csv", "--save", "--html"}
FILE_METAVAR = re.compile(r"\.(png|jpg|gif|mp4|html|csv|parquet|json|svg|pdf)$|^(FILE|DIR)",
                          re.I)
INPUTS = {"design", "source", "compare", "robust"}  # options naming files the CLI only reads
tmp = Path(sys.argv[1])


def leaves(parser, path):
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for sub in subs:
        for name, child in sub.choices.items():
            yield from leaves(child, [*path, name])


def required(parser):
    argv = []
    for a in parser._actions:
        if isinstance(a, argparse._HelpAction) or not (a.required or not a.option_strings):
            continue
        value = str(a.choices[0] if a.choices else "x")
        argv += [value] if not a.option_strings else [a.option_strings[0], value]
    return argv


found, checked = [], []
for path, parser in leaves(build_parser(), []):
    registered = {o.flag: o for o in output_options(parser)}
    for a in parser._actions:
        flags = set(a.option_strings)
        if flags & OUTPUT_FLAGS or (a.option_strings and a.metavar
                                    and FILE_METAVAR.search(str(a.metavar))
                                    and a.dest not in INPUTS):
            found.append(" ".join(path) + " " + a.option_strings[0])
            assert a.option_strings[0] in registered, f"{path} {a.option_strings}: not add_output"
    for o in registered.values():
        if path == ["sweep"]:  # a resumable results folder: its rule is --force-new
            continue
        base = tmp / "_".join([*path, o.dest])
        targets = [base.with_suffix(".png")]
        if o.files is not None or o.folder:
            base.mkdir()
            targets = [base / (o.files[0] if o.files else "x")]
        elif o.companions:
            targets = o.paths(str(targets[0]))
        for target in targets:
            target.write_bytes(b"old")
            value = base if (o.files is not None or o.folder) else targets[0]
            argv = [*path, *required(parser), o.flag, str(value)]
            if o.flag in argv[:-2]:  # the required flag itself, filled with "x"
                k = argv.index(o.flag)
                del argv[k:k + 2]
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(argv)
            assert code == 2 and "--force" in err.getvalue(), (argv, code, err.getvalue())
            assert target.read_bytes() == b"old", argv
            target.unlink()
            checked.append(" ".join(argv[:len(path)]) + " " + o.flag + " " + target.name)
print(json.dumps({"found": found, "checked": checked,
                  "heavy": [m for m in ("jax", "matplotlib", "mujoco", "pandas")
                            if m in sys.modules]}))
'''


def test_every_cli_output_refuses_an_existing_file_without_force(tmp_path: Path) -> None:
    """Walk the whole argparse tree: every output option is an ``add_output`` one, and each
    refuses an existing file (and a companion such as FILE_contact.png) before any work
    (no JAX imported: one subprocess for all of them)."""
    import subprocess
    import sys

    res = subprocess.run([sys.executable, "-c", _WALK, str(tmp_path)], capture_output=True,
                         text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert res.returncode == 0, res.stderr[-3000:]
    got = json.loads(res.stdout.splitlines()[-1])
    assert got["heavy"] == []
    for name in ("simulate --plot", "simulate --animate", "sensitivity local --out",
                 "view3d --out", "report --out", "plot heatmap --out", "plot step --gif",
                 "crosscheck --plot", "refine --out", "robust --out", "sensitivity sobol --csv",
                 "walk --out", "walk --video", "front --out"):
        assert any(c.startswith(name) for c in got["checked"]), (name, got["checked"])
    assert any(c.endswith("_contact.png") for c in got["checked"])


_CHECKED = ("w1", "w2", "w3", "w4", "mu", "min_clearance", "max_end_lean_deg")
_LENIENT = Config(contact="lenient")


def _checked_step(values: jax.Array) -> StepResult:
    design = make_design()
    for i, name in enumerate(_CHECKED):
        design = design.set(name, values[i])
    return simulate_step(design, _LENIENT).result


def test_non_finite_weight_or_threshold_is_refused_or_fails() -> None:
    """On the host a clear error naming the parameter; under jit a failure code (never
    ``ok``, never ``valid``) and the failure penalty as the cost (one compile)."""
    base = make_design()
    with pytest.raises(ValueError, match="w1"):
        simulate(base.set("w1", np.nan), _LENIENT)
    step = jax.jit(_checked_step)
    values = np.array([float(base.get(n)) for n in _CHECKED])
    good = step(values)
    assert Failure(int(good.failure)) is Failure.OK
    for i, name in enumerate(_CHECKED):
        for bad in (np.nan, np.inf):
            result = step(_with(values, i, bad))
            assert Failure(int(result.failure)) is Failure.DIVERGED, (name, bad)
            assert not bool(result.valid) and float(result.margin_time) < 0.0
            assert float(result.cost) == _LENIENT.failure_penalty


# finite values out of range: a negative weight, friction or clearance, a lean limit > 90
_OUT_OF_RANGE = {"w1": -1.0, "mu": -1.0, "min_clearance": -0.01, "max_end_lean_deg": 95.0}


def test_an_out_of_range_design_never_steps_validly_under_jit() -> None:
    """The host's range rules hold where it does not check (under the user's ``jit``, or
    an engine called directly): ``mu = -1`` gave a valid step. Both engines give
    ``diverged`` (one compile of the function above; the kernel engine's lenient fp32
    programs are compiled by ``tests/test_kernel.py`` too)."""
    from strider_jax.engines.kernel.engine import simulate_kernel

    base = make_design()
    step = jax.jit(_checked_step)
    values = np.array([float(base.get(n)) for n in _CHECKED])
    for name, bad in _OUT_OF_RANGE.items():
        with pytest.raises(ValueError, match=name):
            simulate(base.set(name, bad), _LENIENT)
        result = step(_with(values, _CHECKED.index(name), bad))
        assert Failure(int(result.failure)) is Failure.DIVERGED, name
        assert not bool(result.valid) and float(result.cost) == _LENIENT.failure_penalty
    designs = stack_designs([base.set("mu", -1.0), base.set("c4", 1.5), base])
    kernel = simulate_kernel(designs, Config(contact="lenient", precision="f32"))
    assert [Failure(int(f)) for f in kernel.failure][::2] == [Failure.DIVERGED, Failure.OK]
    assert not np.any(np.asarray(kernel.valid)[:2])  # c4 > l4 lands behind: never valid
    from strider_jax.physics.metrics import input_failure  # a CG off its link that stepped
    ok = jax.numpy.zeros((), jax.numpy.int32)
    assert int(jax.jit(input_failure)(base.set("c4", 1.31), ok)) == int(Failure.DIVERGED)
    assert int(jax.jit(input_failure)(base, ok)) == int(Failure.OK)


def _with(values: np.ndarray, i: int, value: float) -> np.ndarray:
    out = values.copy()
    out[i] = value
    return out


HUGE = ('[settings]\nt_max = 0.3\ncontact = "lenient"\nprecision = "f64"\n'
        '[sample]\nmethod = "random"\nn = 999999999999\n[sample.params]\nl3 = [0.5, 1.5]\n')


def test_a_plan_that_does_not_fit_is_refused_before_anything_is_written(
        tmp_path: Path) -> None:
    """1e12 random designs: refused at once (size and limit in the message), no folder,
    no lock, and planning memory does not grow with the number of chunks."""
    import resource

    out = tmp_path / "huge"
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ValueError, match=r"999,999,999,999 designs .* GB .* free"):
        run_sweep(parse_spec(HUGE), out, quiet=True)
    assert not out.exists()
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000  # KiB
    with pytest.raises(ValueError, match=r"chunk of 100,000,000 designs .* --chunk"):
        run_sweep(parse_spec(TINY), tmp_path / "big_chunk", chunk=10**8, quiet=True)
    assert not (tmp_path / "big_chunk").exists()


def test_missing_chunks_are_lazy_and_shared_like_a_list() -> None:
    from strider_jax.sweep.folder import Missing

    for n, done in ((10, [0, 3, 4, 9]), (7, []), (5, [0, 1, 2, 3, 4])):
        lazy, ref = Missing(n, np.array(done)), [i for i in range(n) if i not in done]
        assert list(lazy) == ref and len(lazy) == len(ref)
        for count in (1, 2, 3):
            for index in range(count):
                part = lazy[index::count]
                assert list(part) == [part[k] for k in range(len(part))] == ref[index::count]
    big = Missing(10**9, np.array([5]))
    assert len(big) == 10**9 - 1 and big[10] == 11 and big[1::2][3] == 8
    assert Missing(10, np.array([9])).designs(3, 28) == 27
    assert Missing(10, np.array([], np.int64)).designs(3, 28) == 28


def test_a_full_disk_on_a_trajectory_file_names_it_and_records_the_run(
        other: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from strider_jax.sweep import store
    from strider_jax.sweep.results import runs

    real = store._write_file

    def full(path: Path, data: bytes) -> None:
        if path.parent.name == "trajectories":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path, data)

    monkeypatch.setattr(store, "_write_file", full)
    out = tmp_path / "o"
    with pytest.raises(OSError, match=r"could not write \S*trajectories/chunk-0000000\d"
                                      r"\.parquet \(No space left on device\)"):
        run_sweep(parse_spec(OTHER), out, quiet=True)
    assert "No space left" in runs(out)[-1]["error"] and holder(out) is None


def _files(out: Path) -> dict[str, bytes]:
    return {str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*"))
            if p.is_file()}


def test_a_large_plan_says_its_size_and_expected_time_before_any_chunk(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """With the thresholds lowered so that TINY (8 designs, 3 chunks) is large: its size and
    its expected time, from a pilot batch of its own designs, are said before the first
    chunk is written; the pilot writes nothing, compiles nothing more and changes no bit."""
    import re

    from strider_jax.sweep import estimate, store
    from strider_jax.sweep.results import runs

    monkeypatch.setattr(estimate, "LARGE_PLAN", 8)
    monkeypatch.setattr(estimate, "LARGE_CHUNKS", 3)
    real, said = store.write_chunk, []

    def write(table: object, path: Path) -> None:
        said.append(capsys.readouterr().err)
        real(table, path)

    monkeypatch.setattr(store, "write_chunk", write)
    capsys.readouterr()
    out = tmp_path / "o"
    summary = run_sweep(parse_spec(TINY), out)
    assert "large plan: 8 designs in 3 chunks of 3 (8 to compute" in said[0]
    assert re.search(r"expected [\d.]+ s at [\d,.]+ designs/s, measured on 3 designs of "
                     r"this plan", said[0]), said[0]
    est = summary.to_dict()["estimate"]
    assert est["source"] == "pilot" and est["pilot"]["designs"] == 3
    assert (est["designs"], est["chunks"], est["chunk"]) == (8, 3, 3)
    assert est["expected_s"] > 0 and est["designs_per_s"] > 0 and est["bytes"] > 0
    assert est == json.loads(json.dumps(est)) and runs(out)[-1]["estimate"] == est
    assert summary.complete and summary.compile_count == 1
    assert "said before the run: expected" in summary.format()
    assert sorted(p.name for p in (out / "chunks").iterdir()) == [
        f"chunk-{i:08d}.parquet" for i in range(3)]
    pd.testing.assert_frame_equal(load(out), tiny[1], check_exact=True)


BIG = TINY.replace("num = 4", "num = 500000")
"""TINY's axes at 10^6 designs (333,334 chunks of 3): a large plan on TINY's kernel."""


def test_plan_only_says_size_and_expected_time_and_writes_nothing(
        tiny: tuple[Path, pd.DataFrame], tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    """``strider sweep --plan-only``: a new 10^6-design plan (no folder is created) and a
    partial folder of TINY (no file changes, no lock); --json carries the estimate."""
    import re

    spec = tmp_path / "big.toml"
    spec.write_text(BIG)
    new = tmp_path / "new"
    assert main(["sweep", str(spec), "--out", str(new), "--plan-only", "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["plan_only"] and not new.exists()
    est = got["estimate"]
    assert (est["n_designs"], est["designs"], est["chunks"]) == (10**6, 10**6, 333_334)
    assert est["source"] == "pilot" and est["pilot"]["designs"] == 3
    assert est["expected_s"] == pytest.approx(333_334 * est["pilot"]["batch_s"])
    assert est["text"].startswith("expected ") and got["computed_chunks"] == 0
    out = copy_of(tiny, tmp_path)
    manifest = load_manifest(out)
    del manifest["chunks"]
    (out / "manifest.json").write_text(json.dumps({**manifest, "status": "incomplete"}))
    chunk(out, 1).unlink()
    before = _files(out)
    small = tmp_path / "tiny.toml"
    small.write_text(TINY)
    assert main(["sweep", str(small), "--out", str(out), "--plan-only"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert re.fullmatch(r"tiny: plan only, nothing computed or written: 8 designs in 3 "
                        r"chunks of 3 \(3 designs in 1 chunk to compute, about \d+ B of "
                        r"results\)", lines[0]), lines[0]
    assert lines[1].startswith("expected ") and "2/3 chunks" in lines[2]
    assert _files(out) == before and holder(out) is None
    with pytest.raises(ValueError, match="different sweep"):
        run_sweep(parse_spec(BIG), out, plan_only=True)
    valid = Path(__file__).parents[1] / "sweeps" / "valid_region.toml"
    assert main(["sweep", str(valid), "--out", str(new), "--plan-only"]) == 2
    assert "round by round" in capsys.readouterr().err and not new.exists()


def test_a_full_disk_on_the_best_trajectories_names_the_file_and_records_the_run(
        other: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """ENOSPC writing ``trajectories/best.parquet`` (after every chunk): the error names it
    and the run's record is rewritten with the error. The best designs are re-run on the
    ``other`` fixture's compiled trajectory kernel (batch 3), failed steps included, since
    TINY's 0.3 s steps all end before touchdown."""
    import functools

    from strider_jax.sweep import folder, results, store
    from strider_jax.sweep.kernel import Kernel
    from strider_jax.sweep.results import runs

    def kernel(config, names, devices, batch, trajectories=False):  # noqa: ANN001, ANN202
        return Kernel(config, names, devices, 3, trajectories=trajectories)

    monkeypatch.setattr(folder, "Kernel", kernel)
    monkeypatch.setattr(results, "top_designs",
                        functools.partial(results.top_designs, ok_only=False))
    real = store._write_file

    def full(path: Path, data: bytes) -> None:
        if path.name.startswith(".best."):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path, data)

    monkeypatch.setattr(store, "_write_file", full)
    out = tmp_path / "o"
    with pytest.raises(OSError, match=r"could not write \S*trajectories/best\.parquet \(No "
                                      r"space left on device\)"):
        run_sweep(parse_spec(OTHER + "best = 2\n"), out, quiet=True)
    assert len(runs(out)) == 1 and "best.parquet" in runs(out)[0]["error"]
    assert holder(out) is None and len(load(out)) == 8
