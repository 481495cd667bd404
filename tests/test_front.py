"""The Pareto front (strider_jax.analysis.front, strider front): non-dominance and
hypervolume against brute force on small sets, every front design valid, bad input refused
before JAX."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from strider_jax.analysis.front import (
    DEFAULT_OBJECTIVES,
    FrontError,
    Objective,
    hypervolume,
    minimisation_form,
    nondominated,
    pareto_front,
    parse_objective,
    parse_objectives,
    precheck,
)

SRC = Path(__file__).resolve().parents[1] / "src"


def _brute_nondominated(p: np.ndarray) -> np.ndarray:
    keep = np.ones(len(p), bool)
    for i in range(len(p)):
        for j in range(len(p)):
            if i == j:
                continue
            dominates = np.all(p[j] <= p[i]) and np.any(p[j] < p[i])
            duplicate_before = j < i and np.all(p[j] == p[i])
            if dominates or duplicate_before:
                keep[i] = False
    return keep


def _brute_hypervolume(p: np.ndarray, ref: np.ndarray) -> float:
    """Exact: every cell of the grid of the points' and the reference's coordinates,
    counted where some point dominates it."""
    p = p[np.all(p < ref, axis=1)]
    if not len(p):
        return 0.0
    grids = [np.unique(np.append(p[:, k], ref[k])) for k in range(p.shape[1])]
    total = 0.0
    for cell in itertools.product(*[range(len(g) - 1) for g in grids]):
        lo = np.array([g[c] for g, c in zip(grids, cell, strict=True)])
        hi = np.array([g[c + 1] for g, c in zip(grids, cell, strict=True)])
        if np.any(np.all(p <= lo, axis=1)):
            total += float(np.prod(hi - lo))
    return total


@pytest.mark.parametrize("m", [2, 3, 4])
def test_nondominated_and_hypervolume_against_brute_force(m):
    rng = np.random.default_rng(m)
    for trial in range(20):
        n = int(rng.integers(1, 9))
        p = np.round(rng.random((n, m)), 1)  # ties and duplicates happen
        if trial == 0 and n > 1:
            p[1] = p[0]
        assert np.array_equal(nondominated(p), _brute_nondominated(p)), p
        ref = np.full(m, 1.05)
        assert hypervolume(p, ref) == pytest.approx(_brute_hypervolume(p, ref), abs=1e-12)
    assert hypervolume(np.array([[2.0, 0.0]]), np.array([1.0, 1.0])) == 0.0


def _frame(n: int = 12, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    return pd.DataFrame({
        "design_id": np.arange(n), "l3": rng.uniform(0.5, 1.5, n),
        "stride": rng.uniform(0.1, 1.5, n), "impact_vx": rng.uniform(1, 3, n),
        "impact_vy": rng.uniform(-2, 0, n), "cg_height_change": rng.uniform(-0.05, 0.05, n),
        "stability_margin": rng.uniform(-0.2, 0.4, n), "cost": rng.uniform(1, 10, n),
        "valid": rng.random(n) < 0.6, "failure": "ok",
    })


def test_every_front_design_is_valid_and_non_dominated():
    frame = _frame(40)
    best = frame.index[~frame["valid"]][0]  # an invalid design better than every valid one
    frame.loc[best, ["stride", "impact_vx", "impact_vy", "stability_margin"]] = [9, 0, 0, 9]
    frame.loc[best, "cg_height_change"] = 0.0
    front = pareto_front(frame, axes=("l3",))
    assert len(front.designs) and front.designs["valid"].all()
    assert int(frame.loc[best, "design_id"]) not in set(front.designs["design_id"])
    valid = frame[frame["valid"]]
    from strider_jax.analysis.front import objective_values

    points = minimisation_form(objective_values(valid, DEFAULT_OBJECTIVES), DEFAULT_OBJECTIVES)
    expected = set(valid["design_id"][_brute_nondominated(points)])
    assert set(front.designs["design_id"]) == expected
    js = front.to_json()
    assert [o["name"] for o in js["objectives"]] == [o.name for o in DEFAULT_OBJECTIVES]
    assert set(js) >= {"objectives", "designs", "hypervolume", "reference_point"}
    assert js["n_unstable"] == sum(d["stability_margin"] <= 0 for d in js["designs"])
    assert all({"design_id", "valid", *(o.name for o in DEFAULT_OBJECTIVES)} <= set(d)
               for d in js["designs"])
    speed = np.hypot(valid["impact_vx"], valid["impact_vy"])
    assert js["designs"][0]["impact_speed"] == pytest.approx(
        float(speed[valid["design_id"] == js["designs"][0]["design_id"]].iloc[0]))
    # front sorted by the first objective (stride, max): longest step first
    assert np.all(np.diff(front.designs["stride"]) <= 0)


def test_bad_objectives_and_empty_valid_set():
    with pytest.raises(FrontError, match="sense 'up'"):
        parse_objective("stride:up")
    with pytest.raises(FrontError, match="NAME:min"):
        parse_objective("stride")
    with pytest.raises(FrontError, match="given twice"):
        parse_objectives(["stride:max", "stride:min"])
    frame = _frame()
    with pytest.raises(FrontError, match="'nope' is not a column"):
        pareto_front(frame, (Objective("nope", "min"),))
    with pytest.raises(FrontError, match="--robust"):
        pareto_front(frame, (Objective("p_valid", "max"),))
    with pytest.raises(FrontError, match="no valid design"):
        pareto_front(frame.assign(valid=False))


def _fake_sweep(path: Path, valid: bool, spec_hash: str = "a" * 64) -> Path:
    (path / "chunks").mkdir(parents=True)
    (path / "manifest.json").write_text(json.dumps({"spec_hash": spec_hash, "axes": ["l3"],
                                                    "chunk": len(_frame()), "n_chunks": 1}))
    _frame().assign(valid=valid).drop(columns="failure").to_parquet(
        path / "chunks" / "chunk-00000000.parquet")
    return path


_CASES = """
import contextlib, io, json, sys
from strider_jax.cli import main
out = []
for args in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["front", *args])
    out.append([rc, err.getvalue()])
print(json.dumps({"results": out, "jax": "jax" in sys.modules}))
"""


def test_cli_bad_input_exits_2_before_jax(tmp_path):
    good = _fake_sweep(tmp_path / "good", True)
    empty = _fake_sweep(tmp_path / "empty", False)
    other = _fake_sweep(tmp_path / "other", True, spec_hash="b" * 64)
    robust = tmp_path / "robust"
    robust.mkdir()
    pd.DataFrame({"design_id": [0], "p_valid": [1.0], "robust_cost": [1.0]}).to_parquet(
        robust / "robust.parquet")
    (robust / "robust.json").write_text(json.dumps({"source": str(other)}))
    cases = [
        ((str(good), "--objective", "nope:min"), "'nope' is not a column"),
        ((str(good), "--objective", "stride:best"), "sense 'best' is invalid"),
        ((str(empty),), "no valid design"),
        ((str(good), "--robust", str(robust)), "robustness table of another sweep"),
        ((str(tmp_path / "missing"),), "not a sweep results directory"),
        ((str(good), "--walk", "0"), "steps = 0 is invalid"),
        ((str(good), "--walk", "3", "--walk-path", "up"), "path = 'up' is invalid"),
    ]
    proc = subprocess.run([sys.executable, "-c", _CASES, json.dumps([c[0] for c in cases])],
                          capture_output=True, text=True, check=True,
                          env={"PYTHONPATH": str(SRC), "STRIDER_JAX_CACHE": "off"})
    got = json.loads(proc.stdout)
    for (args, message), (rc, err) in zip(cases, got["results"], strict=True):
        assert rc == 2, (args, err)
        assert message in err, (args, err)
    assert not got["jax"]  # every case refused before JAX was imported
    precheck(good, DEFAULT_OBJECTIVES)  # the good directory passes the checks


def test_tradeoff_names_the_fronts_own_objectives():
    """One line per objective of the front, its role's name where it has one: no line for
    a criterion the front was not taken over (its best valid design may be off the front)."""
    from strider_jax.analysis.front import tradeoff_words

    frame = _frame(40)
    words = tradeoff_words(pareto_front(frame))
    assert [w.split(":")[0] for w in words] == [
        "longest step", "softest landing", "steadiest CG", "most stable tripod"]
    front = pareto_front(frame, (parse_objective("stride:max"), parse_objective("l3:min")))
    words = tradeoff_words(front)
    assert [w.split(":")[0] for w in words] == ["longest step", "lowest l3"]
    best = front.designs.loc[front.designs["l3"].idxmin(), "design_id"]
    assert words[1].startswith(f"lowest l3: design {int(best)} (l3 ")
    robust = frame.assign(p_valid=np.linspace(0.0, 1.0, len(frame)))
    words = tradeoff_words(pareto_front(robust), also=("p_valid",))
    assert words[-1].startswith("most robust of the front: design ")


def test_non_finite_objectives_and_a_front_without_hypervolume_are_explained():
    """Valid designs whose objective is inf (a limit that is off) are not "no valid design";
    a front whose designs all fall short of the reference point says why its hypervolume is
    0 (review of 2026-12-25)."""
    from strider_jax.analysis.front import hypervolume_words

    frame = _frame(8).assign(valid=True, tau_max_flexure=np.inf)
    with pytest.raises(FrontError, match="none of its 8 valid designs .* has a finite value"):
        pareto_front(frame, (Objective("tau_max_flexure", "max"), Objective("stride", "max")))
    short = _frame(8).assign(valid=True, stability_margin=-0.25)  # all below the reference 0
    front = pareto_front(short)
    assert front.hypervolume == 0.0 and len(front.designs)
    assert "no front design is better than the reference point" in hypervolume_words(front)
    assert "better than" not in hypervolume_words(pareto_front(_frame(40)))


def test_reversed_senses_counts_and_a_margins_only_table():
    """An objective in the other sense than its fixed reference (``stride:min``) takes a
    reference from the data (0 m is the best stride, not the worst: the hypervolume was
    always 0); ``p_valid:min`` names the lowest p_valid; the counts say which valid rows
    were left out; a table with margins but no ``valid`` column writes its JSON (review of
    2026-12-25)."""
    from strider_jax.analysis.front import tradeoff

    frame = _frame(40)
    objectives = (parse_objective("stride:min"), parse_objective("impact_speed:min"))
    front = pareto_front(frame, objectives)
    assert front.reference_source == ["data", "fixed"] and front.hypervolume > 0.0
    assert front.reference[0] > frame.loc[frame["valid"], "stride"].max()
    p_valid = np.linspace(0.0, 1.0, len(frame))
    robust = frame.assign(p_valid=p_valid, robust_cost=1.0)
    low = pareto_front(robust, (parse_objective("p_valid:min"),
                                parse_objective("stride:max")))
    role, column, row = tradeoff(low)[0]
    assert (role, column) == ("lowest p_valid", "p_valid")
    assert row["p_valid"] == low.designs["p_valid"].min()
    inf = frame.assign(stride=np.where(np.arange(40) % 4 == 0, np.inf, frame["stride"]))
    left = int((inf["valid"] & ~np.isfinite(inf["stride"])).sum())
    counted = pareto_front(inf)
    assert left and counted.n_left_out == left
    assert counted.n_valid + left == int(frame["valid"].sum())
    assert f"{left} more valid with a non-finite objective" in counted.counts_words()
    from strider_jax.tables.masks import MARGIN_NAMES

    margins = frame.drop(columns="valid").assign(
        **{name: np.where(frame["valid"], 1.0, -1.0) for name in MARGIN_NAMES})
    js = pareto_front(margins).to_json()
    assert js["designs"] and all(d["valid"] for d in js["designs"])
