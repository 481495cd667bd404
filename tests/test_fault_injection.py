"""Fault injection over a sweep's life: after every fault the folder is either complete and
equal (bit for bit) to an undamaged run, or refused with a clear message; never a
silently wrong table.

Faults: SIGKILL at every file event of a sweep (a write half done and done, a rename
before and after; forked children of one server process, so strider_jax is imported
once), a truncated, corrupted or deleted chunk, a corrupted manifest, ENOSPC and EIO
raised from the writer, Ctrl-C once and twice, and two concurrent runs. The counts
(faults injected, tables equal, refused, rows lost) are written to
``<pytest basetemp>/fault_counts.json`` and printed at the end of the module. The default
suite runs a few of each; the whole SIGKILL matrix and the concurrent processes are
``slow``.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
import pytest

from strider_jax.cli import main
from strider_jax.sweep import load, load_manifest, parse_spec, run_sweep
from strider_jax.sweep import store as results_mod
from strider_jax.sweep.lock import LOCK_FILE, FolderInUse, holder
from strider_jax.sweep.results import runs
from sweep_interrupts import CHILD, FORK_SERVER, TINY, child_env

COUNTS = {"faults_injected": 0, "tables_equal": 0, "refused_clearly": 0, "rows_lost": 0,
          "wrong_tables": 0}
EVENTS = 36
"""File events of a TINY sweep: manifest 1-4, then per chunk 8 (data half written and
written, its record's four, the data's rename before and after), run record, manifest."""
FAST_KILLS = (5, 11)


@pytest.fixture(scope="module", autouse=True)
def fault_report(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    yield
    path = tmp_path_factory.getbasetemp() / "fault_counts.json"
    path.write_text(json.dumps(COUNTS, indent=2) + "\n")
    sys.__stderr__.write(f"\nfault injection: {json.dumps(COUNTS)} ({path})\n")


@pytest.fixture(scope="module")
def ref(tmp_path_factory: pytest.TempPathFactory) -> pd.DataFrame:
    out = tmp_path_factory.mktemp("fault_ref") / "ref"
    assert run_sweep(parse_spec(TINY), out, quiet=True).complete
    return load(out)


def settle(out: Path, ref: pd.DataFrame, computed: int | None = None) -> str:
    """Count one injected fault: resume the folder, then compare with ``ref``; where
    ``computed`` is given, the resume recomputed exactly that many chunks.

    Returns ``"equal"`` or ``"refused"``; a resumed table unequal to ``ref`` fails.
    """
    COUNTS["faults_injected"] += 1
    try:
        summary = run_sweep(parse_spec(TINY), out, quiet=True)
    except ValueError as err:
        assert str(out) in str(err) or "--" in str(err), err  # names the folder or a flag
        COUNTS["refused_clearly"] += 1
        return "refused"
    got = load(out)
    COUNTS["rows_lost"] += max(0, len(ref) - len(got))
    assert summary.complete and summary.rows == len(ref)
    assert computed is None or summary.computed_chunks == computed
    try:
        pd.testing.assert_frame_equal(got, ref, check_exact=True)
    except AssertionError:
        COUNTS["wrong_tables"] += 1
        raise
    assert not list(out.rglob("*.tmp")) and not (out / LOCK_FILE).exists()
    COUNTS["tables_equal"] += 1
    return "equal"


def fork_kills(plans: list[str], tmp_path: Path,
               tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, object]]:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    env = child_env(tmp_path_factory, PYTHONPATH=os.pathsep.join(sys.path))
    res = subprocess.run([sys.executable, "-c", FORK_SERVER, str(spec), str(tmp_path), *plans],
                         env=env, capture_output=True, text=True, timeout=1200)
    assert res.returncode == 0, res.stderr[-3000:]
    return [json.loads(line) for line in res.stdout.splitlines() if line.startswith("{")]


def check_kills(ks: list[int], ref: pd.DataFrame, tmp_path: Path,
                tmp_path_factory: pytest.TempPathFactory) -> None:
    outcomes = fork_kills([f"kill:{k}" for k in ks], tmp_path, tmp_path_factory)
    assert [o["plan"] for o in outcomes] == [f"kill:{k}" for k in ks]
    for o in outcomes:
        assert o["killed"], o
        assert settle(Path(str(o["out"])), ref) == "equal", o


def test_sigkill_at_a_few_points(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory,
                                 ref: pd.DataFrame) -> None:
    """SIGKILL with chunk 0 half written and just before chunk 0 is renamed into place;
    and a plan one past the last file event, which finishes (so EVENTS is the count)."""
    plans = [f"kill:{k}" for k in FAST_KILLS] + [f"kill:{EVENTS + 1}"]
    *killed, whole = fork_kills(plans, tmp_path, tmp_path_factory)
    assert not whole["killed"] and whole["code"] == 0
    pd.testing.assert_frame_equal(load(Path(str(whole["out"]))), ref, check_exact=True)
    for o in killed:
        assert o["killed"], o
        assert settle(Path(str(o["out"])), ref) == "equal", o


@pytest.mark.slow
def test_sigkill_at_every_file_event(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory,
                                     ref: pd.DataFrame) -> None:
    """SIGKILL at each of the EVENTS file events (every write half done and done, every
    rename before and after) of creating, writing 3 chunks and finishing a sweep."""
    check_kills([k for k in range(1, EVENTS + 1) if k not in FAST_KILLS], ref, tmp_path,
                tmp_path_factory)


@pytest.fixture
def copy(tmp_path: Path, tmp_path_factory: pytest.TempPathFactory,
         ref: pd.DataFrame) -> Path:
    src = tmp_path_factory.getbasetemp() / "fault_done"
    if not src.exists():
        run_sweep(parse_spec(TINY), src, quiet=True)
    out = tmp_path / "sweep"
    shutil.copytree(src, out)
    return out


def _chunk(out: Path, i: int) -> Path:
    return out / "chunks" / f"chunk-{i:08d}.parquet"


DAMAGE: dict[str, Callable[[Path], None]] = {
    "truncated chunk": lambda o: _chunk(o, 0).write_bytes(_chunk(o, 0).read_bytes()[:50]),
    "empty chunk": lambda o: _chunk(o, 2).write_bytes(b""),
    "corrupted chunk": lambda o: _chunk(o, 1).write_bytes(
        _chunk(o, 1).read_bytes()[::-1]),
    "deleted chunk": lambda o: _chunk(o, 1).unlink(),
    "deleted chunk and record": lambda o: [_chunk(o, 1).unlink(),
                                           (o / "records" / "chunk-00000001.json").unlink()],
    "corrupted manifest": lambda o: (o / "manifest.json").write_bytes(b"\x89garbage"),
    "truncated manifest": lambda o: (o / "manifest.json").write_text(
        (o / "manifest.json").read_text()[:200]),
    "deleted manifest": lambda o: (o / "manifest.json").unlink(),
    "corrupted run record": lambda o: next((o / "runs").glob("*.json")).write_text("{"),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damage_after_a_finished_sweep(copy: Path, ref: pd.DataFrame, damage: str) -> None:
    """The resume recomputes exactly the damaged or missing chunk (none for a manifest or
    a run record) and keeps every damaged file it replaces under ``damaged/``: a changed
    chunk, a missing chunk's orphan record, a damaged manifest."""
    watched = [*(copy / "chunks").glob("*.parquet"), *(copy / "records").glob("*.json"),
               copy / "manifest.json"]
    before = {p: p.read_bytes() for p in watched}
    DAMAGE[damage](copy)
    changed = {p.relative_to(copy).as_posix(): p.read_bytes() for p in watched
               if p.exists() and p.read_bytes() != before[p]}
    orphans = {f"records/{p.stem}.json": before[copy / "records" / f"{p.stem}.json"]
               for p in watched if p.suffix == ".parquet" and not p.exists()
               and (copy / "records" / f"{p.stem}.json").exists()}
    if "run record" not in damage:
        with pytest.raises(ValueError, match="chunk-0000000|manifest.json"):
            load(copy)
    assert settle(copy, ref, computed=1 if "chunk" in damage else 0) == "equal"
    kept = {"/".join(p.relative_to(copy).parts[2:]): p.read_bytes()
            for p in (copy / "damaged").rglob("*") if p.is_file()}
    wanted = {**orphans, **{k: v for k, v in changed.items()
                            if k.startswith("chunks/") or k == "manifest.json"}}
    assert {k: v for k, v in kept.items() if k in wanted or k.startswith("chunks/")
            or k == "manifest.json"} == wanted, sorted(kept)
    moved = [f for f in (copy / "damaged").rglob("*") if f.is_file()]
    assert (copy / "damaged").exists() == bool(moved)  # no empty folders where none moved


def test_an_interrupted_sweep_that_keeps_trajectories_resumes(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """Its manifest says it keeps trajectories (``keep_trajectories``) and gets their records
    at the end; the resume and ``strider info`` of an unfinished one took the flag for the
    records (a ``TypeError``: only ``--force-new`` got out, losing every chunk), as in a
    folder of the older layout (``"trajectories": true``) made here."""
    spec = parse_spec(TINY + "[output]\ntrajectories = true\nbest = 2\n")
    out = tmp_path / "traj"
    assert run_sweep(spec, out, quiet=True).complete
    manifest = load_manifest(out)
    assert manifest["keep_trajectories"] is True
    assert isinstance(manifest["trajectories"], dict)
    _partial(out)
    older = {k: v for k, v in load_manifest(out).items() if k != "keep_trajectories"}
    (out / "manifest.json").write_text(json.dumps({**older, "trajectories": True}))
    assert main(["info", str(out)]) == 0
    capsys.readouterr()
    summary = run_sweep(spec, out, quiet=True)
    assert summary.complete and summary.computed_chunks == 1
    assert isinstance(load_manifest(out)["trajectories"], dict)


def _partial(out: Path) -> str:
    """Make a finished TINY copy partial (chunk 2 and its record gone, the manifest as a run
    leaves it before the last chunk); returns the partial note."""
    manifest = load_manifest(out)
    for key in ("chunks", "trajectories"):
        manifest.pop(key, None)
    (out / "manifest.json").write_text(json.dumps({**manifest, "status": "incomplete"}))
    _chunk(out, 2).unlink()
    (out / "records" / "chunk-00000002.json").unlink()
    return "partial: 2 of 3 chunks (1 missing: chunk-00000002); best of what is there"


def _mark_valid(out: Path, i: int) -> None:
    """Rewrite chunk ``i`` (with its record) with every row a valid step: TINY's 0.3 s
    steps end before touchdown, and the front is taken over valid steps."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(_chunk(out, i))
    k = table.schema.get_field_index("valid")
    table = table.set_column(k, "valid", pa.array([True] * table.num_rows))
    results_mod.write_chunk(table, _chunk(out, i))


def test_top_report_and_front_on_a_partial_sweep_say_so_first(
        copy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The first line of ``top``, ``front`` and ``report`` (stdout and the HTML page), the
    first key of ``top --json`` and ``front --json`` and of ``front.json`` say partial;
    ``front`` on a damaged chunk names it (its pre-JAX check verifies the chunks)."""
    line = _partial(copy)
    _mark_valid(copy, 0)
    capsys.readouterr()
    assert main(["top", str(copy), "--all"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line
    for argv in (["top", str(copy), "--json"],
                 ["front", str(copy), "--json", "--out", str(tmp_path / "f")]):
        assert main(argv) == 0
        text = capsys.readouterr().out
        assert text.splitlines()[1] == '  "partial": true,', argv
        got = json.loads(text)
        assert got["note"] == line and got["missing_chunks"] == [2], argv
    assert len(got["designs"]) >= 1  # the front of chunk 0's three valid rows
    front_json = json.loads((tmp_path / "f" / "front.json").read_text())
    assert next(iter(front_json)) == "partial" and front_json["note"] == line
    assert main(["front", str(copy)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line
    html = tmp_path / "r.html"
    assert main(["report", str(copy), "--out", str(html), "--sobol-n", "0", "--paper-n", "0",
                 "--no-strobe", "--quiet"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == line
    page = html.read_text()
    assert page.split("<body>", 1)[1].startswith(f"<p class=partial>{line}</p>")
    assert "<title>STriDER sweep report (partial)</title>" in page
    _chunk(copy, 1).write_bytes(_chunk(copy, 1).read_bytes()[:60])
    assert main(["front", str(copy)]) == 2
    assert "chunk-00000001.parquet" in capsys.readouterr().err


def test_a_full_disk_at_the_last_manifest_write_names_it_and_records_the_run(
        tmp_path: Path, ref: pd.DataFrame, monkeypatch: pytest.MonkeyPatch) -> None:
    """ENOSPC on the final manifest (every chunk written): the error names manifest.json,
    the run's record is rewritten with the error, and a rerun finishes the folder."""
    real, calls = results_mod._write_file, []

    def full(path: Path, data: bytes) -> None:
        if path.name.startswith(".manifest.json"):
            calls.append(path)
            if len(calls) == 2:  # 1: the new folder's, 2: the finished sweep's
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path, data)

    monkeypatch.setattr(results_mod, "_write_file", full)
    out = tmp_path / "sweep"
    with pytest.raises(OSError, match=r"could not write \S*manifest\.json \(No space left"):
        run_sweep(parse_spec(TINY), out, quiet=True)
    assert len(runs(out)) == 1 and "manifest.json" in runs(out)[0]["error"]
    assert runs(out)[0]["interrupted"] and holder(out) is None
    monkeypatch.setattr(results_mod, "_write_file", real)
    assert settle(out, ref) == "equal"


@pytest.mark.parametrize(("code", "target"), [
    (errno.ENOSPC, ".chunk-00000001"), (errno.EIO, ".chunk-00000000"),
    (errno.ENOSPC, ".chunk-00000002.json"), (errno.EIO, ".manifest.json"),
])
def test_enospc_and_eio_from_the_writer(tmp_path: Path, ref: pd.DataFrame,
                                        monkeypatch: pytest.MonkeyPatch, code: int,
                                        target: str) -> None:
    real = results_mod._write_file
    calls = []

    def failing(path: Path, data: bytes) -> None:
        if path.name.startswith(target) and not calls:
            calls.append(path)
            raise OSError(code, os.strerror(code))
        real(path, data)

    out = tmp_path / "sweep"
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    monkeypatch.setattr(results_mod, "_write_file", failing)
    if target == ".manifest.json":  # the very first write: nothing to keep
        with pytest.raises(OSError, match=os.strerror(code)):
            run_sweep(parse_spec(TINY), out, quiet=True)
    else:
        with pytest.raises(OSError, match=rf"could not write .*{os.strerror(code)}.*resume"):
            run_sweep(parse_spec(TINY), out, quiet=True)
        assert len(load(out)) < len(ref)  # the finished chunks load, nothing damaged
        record = runs(out)[-1]  # a failed run leaves its record, saying why
        assert record["interrupted"] and "could not write" in record["error"]
    assert calls and not list(out.rglob("*.tmp")) and holder(out) is None
    monkeypatch.setattr(results_mod, "_write_file", real)
    assert settle(out, ref) == "equal"


def test_enospc_in_the_cli_exits_1_with_a_message(tmp_path: Path, ref: pd.DataFrame,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    real = results_mod._write_file

    def full(path: Path, data: bytes) -> None:
        if path.name.startswith(".chunk-00000002"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real(path, data)

    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    monkeypatch.setattr(results_mod, "_write_file", full)
    assert main(["sweep", str(spec), "--out", str(tmp_path / "o"), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "chunk-00000002" in err and "resume" in err
    monkeypatch.setattr(results_mod, "_write_file", real)
    assert settle(tmp_path / "o", ref) == "equal"


@pytest.mark.parametrize("presses", [1, 2])
def test_ctrl_c_once_and_twice(tmp_path: Path, ref: pd.DataFrame,
                               monkeypatch: pytest.MonkeyPatch, presses: int) -> None:
    real = results_mod.write_chunk

    def interrupting(table: object, path: Path) -> None:
        real(table, path)
        if path.name == "chunk-00000000.parquet":
            for _ in range(presses):
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.05)

    monkeypatch.setattr(results_mod, "write_chunk", interrupting)
    out = tmp_path / "sweep"
    if presses == 1:  # stops after the chunks in flight (here possibly all of them)
        summary = run_sweep(parse_spec(TINY), out, quiet=True)
        assert summary.interrupted != summary.complete
        status = "complete" if summary.complete else "incomplete"
    else:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(parse_spec(TINY), out, quiet=True)
        status = "incomplete"
    assert holder(out) is None and load_manifest(out)["status"] == status
    monkeypatch.setattr(results_mod, "write_chunk", real)
    assert settle(out, ref) == "equal"


@pytest.mark.slow
def test_two_concurrent_runs_and_a_killed_one(tmp_path: Path, ref: pd.DataFrame,
                                              tmp_path_factory: pytest.TempPathFactory,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """A second run (API and CLI) on a folder a running sweep holds is refused at once,
    naming the process; after the first is SIGKILLed its stale lock is taken over."""
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "sweep"
    env = child_env(tmp_path_factory, PYTHONPATH=os.pathsep.join(sys.path),
                    STRIDER_FAULT="slow:2")
    for kill in (False, True):
        proc = subprocess.Popen([sys.executable, "-c", CHILD, "sweep", str(spec), "--out",
                                 str(out), "--quiet"], env=env, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 300
        while (holder(out) or {}).get("pid") != proc.pid and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
            time.sleep(0.05)
        COUNTS["faults_injected"] += 1
        t0 = time.monotonic()
        with pytest.raises(FolderInUse, match=rf"in use by process {proc.pid} on .*sweep"):
            run_sweep(parse_spec(TINY), out, quiet=True)
        assert main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
        assert f"in use by process {proc.pid}" in capsys.readouterr().err
        assert time.monotonic() - t0 < 30  # refused at once, not after waiting
        COUNTS["refused_clearly"] += 1
        if kill:
            proc.send_signal(signal.SIGKILL)
            proc.wait()
            assert settle(out, ref) == "equal"  # takes the stale lock over
        else:
            assert proc.wait(timeout=600) == 0, proc.stderr.read().decode()[-2000:]
            COUNTS["tables_equal"] += 1
            pd.testing.assert_frame_equal(load(out), ref, check_exact=True)
            shutil.rmtree(out)


LONG = ('[settings]\nt_max = 0.3\ncontact = "lenient"\nprecision = "f64"\n[run]\nchunk = 64\n'
        '[sample]\nmethod = "random"\nn = 100000000\n[sample.params]\nl3 = [0.5, 1.5]\n')
"""1e8 designs: a large plan (said first) that would take hours here."""


def test_sigterm_ends_a_large_run_within_10_s(tmp_path: Path,
                                              tmp_path_factory: pytest.TempPathFactory) -> None:
    """SIGTERM a ``strider sweep`` of 1e8 designs once it holds its folder (compiling or
    computing): it exits within 10 s, leaving its run record and no lock; finished chunks
    verify."""
    spec = tmp_path / "long.toml"
    spec.write_text(LONG)
    out = tmp_path / "o"
    env = child_env(tmp_path_factory, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen([sys.executable, "-m", "strider_jax.cli", "sweep", str(spec),
                             "--out", str(out)], env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (out / "manifest.json").exists() and time.monotonic() < deadline:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            time.sleep(0.05)
        time.sleep(1.0)
        proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        _, err = proc.communicate(timeout=30)
        assert time.monotonic() - sent < 10.0, err
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "large plan: 100,000,000 designs" in err
    assert not (out / LOCK_FILE).exists()
    assert runs(out) and runs(out)[-1]["interrupted"]
    load(out)  # whatever finished verifies


def test_runs_started_in_one_second_keep_a_record_each(tmp_path: Path) -> None:
    """A run's record is named by its start to the microsecond: four runs of one process in
    one second left three records (each named to the second)."""
    for _ in range(4):
        results_mod.write_run_record(tmp_path, results_mod.now("microseconds"), {})
    assert len(runs(tmp_path)) == 4
