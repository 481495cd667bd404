"""[sample] method = "valid" (strider_jax.sweep.sampling): distinct designs, resume, the
front of its table. One tiny sweep (2 rounds of 8 designs), shared by the tests."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from strider_jax.sweep import SpecError, load, parse_spec, run_sweep
from strider_jax.sweep.sampling import distinct_count, to_unit

# a small box around a valid lift-off step of the main job's sample (sweep design 665)
SPEC = """
name = "valid_tiny"
[settings]
precision = "f64"
c4 = 0.4137
k = 8.061
shank_angle0_deg = -13.33
cg_offset = 0.02
[sample]
method = "valid"
n = 16
round = 8
start = 8
seed = 0
[sample.params]
l3 = [0.78, 0.88]
l4 = [0.86, 0.95]
"""


@pytest.fixture(scope="module")
def sampled(tmp_path_factory):
    out = tmp_path_factory.mktemp("valid") / "sweep"
    spec = parse_spec(SPEC)
    run_sweep(spec, out, quiet=True)
    return spec, out, load(out)


def test_rounds_are_distinct_and_labelled(sampled):
    spec, _, frame = sampled
    assert len(frame) == 16
    assert list(frame["round"]) == [0] * 8 + [1] * 8
    assert set(frame["found_by"][:8].astype(str)) == {"sobol"}
    assert set(frame["found_by"][8:].astype(str)) <= {"neighbour", "near_valid", "sobol"}
    unit = to_unit(spec.sample.params, {p.name: frame[p.name] for p in spec.sample.params})
    d = np.linalg.norm(unit[:, None] - unit[None], axis=-1) + np.eye(len(unit))
    assert d.min() >= spec.sample.valid.distance
    assert distinct_count(unit, spec.sample.valid.distance) == 16
    assert distinct_count(np.vstack([unit, unit[:3] + 1e-3]), 0.02) == 16
    assert frame["valid"].any()


def test_resume_recomputes_the_same_round(sampled, tmp_path):
    spec, out, frame = sampled
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    for path in [*copy.glob("chunks/chunk-00000001.parquet"),
                 *copy.glob("records/chunk-00000001.json")]:
        path.unlink()
    summary = run_sweep(spec, copy, quiet=True)
    assert summary.computed_chunks == 1 and summary.complete
    again = load(copy)
    assert again[["design_id", "l3", "l4", "found_by", "round", "valid"]].astype(str).equals(
        frame[["design_id", "l3", "l4", "found_by", "round", "valid"]].astype(str))


def test_a_resume_plans_each_round_from_every_earlier_one(tmp_path, monkeypatch):
    """Rounds 1 and 3 of 4 lost: round 3 is planned from rounds 0-2 as in the run that
    lost nothing (it saw rounds 0 and 1 only: its designs differed); an interrupted run
    leaves its record (``interrupted``)."""
    from strider_jax.sweep.results import runs
    from sweep_interrupts import sigint_after_first_chunk

    spec = parse_spec(SPEC.replace("n = 16", "n = 32"))
    out = tmp_path / "sweep"
    run_sweep(spec, out, quiet=True)
    whole = load(out)
    for i in (1, 3):
        for path in [*out.glob(f"chunks/chunk-0000000{i}.parquet"),
                     *out.glob(f"records/chunk-0000000{i}.json")]:
            path.unlink()
    assert run_sweep(spec, out, quiet=True).computed_chunks == 2
    columns = ["design_id", "l3", "l4", "found_by", "round", "valid", "cost"]
    assert load(out)[columns].astype(str).equals(whole[columns].astype(str))
    cut = tmp_path / "cut"
    with sigint_after_first_chunk(monkeypatch), pytest.raises(KeyboardInterrupt):
        run_sweep(spec, cut, quiet=True)
    assert [r["interrupted"] for r in runs(cut)] == [True]
    assert run_sweep(spec, cut, quiet=True).complete and len(runs(cut)) == 2


def test_front_of_a_sampled_sweep_is_valid_and_crosscheck_reads_it(sampled, tmp_path):
    from strider_jax.analysis.front import front_of_sweep, write_front
    from strider_jax.crosscheck.confirm import designs_from_dir
    from strider_jax.sweep.results import sweep_settings

    _, out, _ = sampled
    front = front_of_sweep(out)
    assert len(front.designs) and front.designs["valid"].all()
    write_front(front, tmp_path / "front", sweep_settings(out))
    design, ids, config, kind = designs_from_dir(tmp_path / "front", top=50)
    assert kind == "front" and list(ids) == list(front.designs["design_id"])
    assert config["contact"] == "liftoff"
    assert np.allclose(np.asarray(design.length)[:, 2], front.designs["l3"])


@pytest.mark.parametrize("change, message", [
    ("round = 8", "round = 5 is invalid"),
    ("method = \"valid\"", "sample.round is a key of method"),
    ("start = 8", "start = 12 is invalid"),
])
def test_spec_errors(change, message):
    text = {"round = 8": SPEC.replace("round = 8", "round = 5"),
            "method = \"valid\"": SPEC.replace('method = "valid"', 'method = "sobol"'),
            "start = 8": SPEC.replace("start = 8", "start = 12")}[change]
    with pytest.raises(SpecError, match=message):
        parse_spec(text)


def test_cli_front_json_of_a_sampled_sweep(sampled, capsys, tmp_path):
    import json

    from strider_jax.cli import main

    _, out, frame = sampled
    assert main(["front", str(out), "--objective", "stride:max", "--objective",
                 "impact_speed:min", "--json", "--out", str(tmp_path / "f")]) == 0
    js = json.loads(capsys.readouterr().out)
    assert {"objectives", "designs", "hypervolume", "reference_point"} <= set(js)
    assert js["objectives"] == [{"name": "stride", "sense": "max"},
                                {"name": "impact_speed", "sense": "min"}]
    valid_ids = set(frame["design_id"][frame["valid"]])
    assert js["designs"] and all(d["valid"] and d["design_id"] in valid_ids
                                 for d in js["designs"])
    assert js["reference_point"] == [0.0, 6.0] and js["hypervolume"] > 0.0
    assert main(["front", str(out), "--out", str(tmp_path / "f")]) == 2  # no --force
    assert "already holds output" in capsys.readouterr().err
    import pandas as pd

    from strider_jax.analysis.front import front_of_sweep, parse_objectives

    ids = sorted(valid_ids)[:3]  # a robustness table of three valid designs: the front is
    robust = tmp_path / "robust"  # taken over them, the counts say so
    robust.mkdir()
    pd.DataFrame({"design_id": ids, "p_valid": [1.0, 0.5, 0.25],
                  "robust_cost": [1.0, 2.0, 3.0]}).to_parquet(robust / "robust.parquet")
    (robust / "robust.json").write_text(json.dumps({"source": str(out)}))
    held = front_of_sweep(out, parse_objectives(["p_valid:max", "stride:max"]), robust)
    assert held.n_rows == len(frame) and held.n_valid == 3
    assert "among the 3 designs of the robustness table" in held.counts_words()
