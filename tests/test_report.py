"""The HTML report and its paper-comparison decisions."""

from __future__ import annotations

import base64
import itertools
import re

import numpy as np
import pandas as pd
import pytest

from strider_jax import Config, design_from_columns, simulate
from strider_jax.analysis.studies import (
    PAPER_RANGES,
    fixed_settings,
    paper_claims,
    paper_studies,
    sweep_config,
)
from strider_jax.cli import main
from strider_jax.report.page import MODEL_WORDS, build_report
from strider_jax.tables.frames import FAILURE_DTYPE, results_frame

AXES = ["l3", "l4", "c4"]


def _study(param: str, values, metrics: dict, failed=None,
           code: str = "immediate_contact") -> pd.DataFrame:
    values = np.asarray(values, float)
    failed = np.zeros(len(values), bool) if failed is None else np.asarray(failed)
    data = {"design_id": np.arange(len(values)), param: values,
            "initial_penetration": np.full(len(values), 0.05)}
    data.update({m: np.asarray(v, float) for m, v in metrics.items()})
    labels = np.where(failed, code, "ok")
    data["failure"] = pd.Categorical(labels, dtype=FAILURE_DTYPE)
    return pd.DataFrame(data)


def _paper_like(sign: int = 1) -> dict:
    """Synthetic studies behaving as the paper says (sign=1) or the opposite (-1)."""
    x3 = np.linspace(0.5, 1.5, 21)
    vy3 = np.where(x3 <= 0.9, -(2.0 - x3), -(1.1 - 0.1 * (x3 - 0.9)))
    l3 = _study("l3", x3, {"max_clearance": 0.3 - sign * 0.1 * x3,
                           "clearance_peak_time": 0.6 - sign * 0.1 * x3,
                           "impact_vy": vy3 if sign > 0 else -(0.5 + x3)})
    x4 = np.linspace(0.5, 1.5, 21)
    l4 = _study("l4", x4, {"max_clearance": 0.3 - sign * 0.1 * x4,
                           "clearance_peak_time": 0.45 + (0.0 if sign > 0 else 2 * (x4 - 1)),
                           "impact_vy": -1.2 - (0.0 if sign > 0 else 5 * (x4 - 1))},
                failed=x4 < 1.1 - 1e-9 if sign > 0 else x4 > 1.3)
    x5 = np.linspace(0.0, 0.75, 21)
    c4 = _study("c4", x5, {"max_clearance": 0.1 + sign * 0.1 * x5,
                           "clearance_peak_time": 0.5 + 0 * x5,
                           "impact_vy": -(1.0 + sign * x5)},
                failed=x5 < 0.15 - 1e-9 if sign > 0 else np.zeros(21, bool))
    studies = {"l3/lenient": (l3, None), "l4/lenient": (l4, None), "c4/lenient": (c4, None)}
    for p, f in (("l3", l3), ("l4", l4), ("c4", c4)):
        studies[f"{p}/strict"] = (f, None)
    return studies


def _lenient_threshold(c) -> bool:
    return c.source.startswith("Sec.") and c.contact == "lenient"


def test_paper_claims_reproduced_by_paper_like_data():
    claims = paper_claims(_paper_like(+1))
    assert len(claims) == 13  # lenient 9 + 2, strict 2
    # the failure thresholds name immediate_contact, which only strict contact has
    assert all(c.reproduced is None and "strict contact decides" in c.evidence
               for c in claims if _lenient_threshold(c))
    assert all(c.reproduced is True for c in claims if not _lenient_threshold(c)), [
        c for c in claims if not c.reproduced]
    assert {c.contact for c in claims} == {"lenient", "strict"}
    c = claims[0]
    assert c.source == "Fig. 8" and "rho = -1.00" in c.evidence and "0.05 m below" in c.evidence


def test_paper_claims_refuted_by_opposite_data():
    claims = paper_claims(_paper_like(-1))
    assert all(c.reproduced is False for c in claims if not _lenient_threshold(c)), [
        c for c in claims if c.reproduced]
    by = {(c.source, c.contact, c.claim[:30]): c for c in claims if c.contact == "strict"}
    l4_fail = [c for k, c in by.items() if k[0] == "Sec. l4"][0]
    assert "l4 < 1.1 m: 0/12 fail (none); l4 >= 1.1 m: 5/9 succeed" in l4_fail.evidence
    c4_fail = [c for k, c in by.items() if k[0] == "Sec. c4"][0]
    assert "c4 < 0.15 m: 0/4 fail" in c4_fail.evidence


def test_paper_claims_undecided_without_successes():
    studies = _paper_like(+1)
    f = studies["l3/lenient"][0].copy()
    f["failure"] = pd.Categorical(["fell"] * len(f), dtype=FAILURE_DTYPE)
    studies["l3/lenient"] = (f, None)
    claims = paper_claims(studies)
    l3 = [c for c in claims if c.source in ("Fig. 8", "Fig. 9")]
    assert len(l3) == 4 and all(c.reproduced is None for c in l3)


def test_threshold_one_grid_step_and_failure_mode():
    studies = _paper_like(+1)
    f = studies["l4/strict"][0].copy()

    def decide(boundary, code="immediate_contact"):
        f["failure"] = pd.Categorical(np.where(f["l4"] < boundary - 1e-9, code, "ok"),
                                      dtype=FAILURE_DTYPE)
        studies["l4/strict"] = (f, None)
        (c,) = [c for c in paper_claims(studies)
                if c.source == "Sec. l4" and c.contact == "strict"]
        return c

    c = decide(1.25)
    assert c.reproduced is False and "smallest successful l4 = 1.25 m" in c.evidence
    assert decide(1.15).reproduced is True  # one grid step (0.05 m) above 1.1
    c = decide(1.1, code="infeasible_start")  # fails below 1.1 m, but not by impact
    assert c.reproduced is False and "infeasible_start x12" in c.evidence
    c = decide(9.0)  # every design fails: no threshold to place (it read as refuted)
    assert c.reproduced is None and "every design fails" in c.evidence


def test_a_trend_is_decided_in_each_separate_range_of_successes():
    """Two ranges of successful designs, each decreasing as the paper says but the second
    higher: pooled, the clearance rises with l3 (rho +0.53 refuted Fig. 8 in lenient
    contact); decided in each range it is reproduced, and a range against it refutes."""
    studies = _paper_like(+1)
    x = studies["l3/lenient"][0]["l3"].to_numpy()
    for second, expected in ((lambda x: 2.0 - 0.2 * x, True), (lambda x: 0.5 + 0.2 * x, False)):
        f = studies["l3/lenient"][0].copy()
        f["max_clearance"] = np.where(x <= 0.9 + 1e-9, 0.3 - 0.1 * x, second(x))
        f["failure"] = pd.Categorical(np.where((x > 0.9) & (x < 1.2), "fell", "ok"),
                                      dtype=FAILURE_DTYPE)
        studies["l3/lenient"] = (f, None)
        (c,) = [c for c in paper_claims(studies) if c.source == "Fig. 8"
                and c.contact == "lenient" and "clearance decreases" in c.claim]
        assert c.reproduced is expected and "separate ranges of successes" in c.evidence
    # a value with an ok and a failed design ends a range, whatever the rows' order
    from strider_jax.analysis.studies import _success_runs

    rows = pd.DataFrame({"l3": [0.1, 0.2, 0.2, 0.3, 0.4, 0.5],
                         "failure": ["ok", "ok", "fell", "ok", "ok", "ok"]})
    for order in ([0, 1, 2, 3, 4, 5], [0, 2, 1, 3, 4, 5]):
        runs = _success_runs(rows.iloc[order], "l3", -np.inf, np.inf)
        assert [list(r["l3"]) for r in runs] == [[0.1], [0.3, 0.4, 0.5]]


def test_sweep_config_and_fixed_settings():
    cfg = sweep_config({"precision": "f64", "config": {"dt": 0.002, "t_max": 1.5,
                                                       "contact": "strict"}})
    assert (cfg.dt, cfg.t_max, cfg.contact.value) == (0.002, 1.5, "strict")
    frame = pd.DataFrame({"l3": [0.5, 0.6], "m4": [1.5, 1.5], "k": [5.0, 5.0],
                          "inertia_scale": [1.0, 1.0], "l4": [1.3, 1.3], "I4": [0.3, 0.3]})
    assert fixed_settings(frame, ["l3"]) == {"m4": 1.5, "I4": 0.3}


@pytest.fixture(scope="module")
def grid_frame() -> pd.DataFrame:
    # the batch shape of tests/test_plots.py's grid (one compile per suite)
    g = np.array(list(itertools.product((0.5, 1.0, 1.5), (1.1, 1.3, 1.5), (0.05, 0.42)))).T
    design = design_from_columns(dict(zip(AXES, g, strict=True)), g.shape[1])
    return results_frame(design, simulate(design, Config(contact="lenient")).result)


@pytest.fixture(scope="module")
def studies():
    # lenient without trajectories: the grid's batch shape and Config (one compile a suite)
    return paper_studies(n=6, trajectories=False, contacts=("lenient",))


def test_paper_studies_are_one_at_a_time(studies):
    assert set(studies) == {f"{p}/lenient" for p in PAPER_RANGES}
    for p, (lo, hi) in PAPER_RANGES.items():
        frame, traj = studies[f"{p}/lenient"]
        np.testing.assert_allclose(frame[p], np.linspace(lo, hi, 6))
        for q in PAPER_RANGES:
            if q != p:
                assert frame[q].nunique() == 1
        assert traj is None
    nominal = studies["l3/lenient"][0].iloc[0]  # l3 = 0.5: Table 2 itself
    assert nominal["step_time"] == pytest.approx(0.6176, abs=1e-4)


@pytest.mark.slow
def test_paper_studies_strict_and_trajectories():
    studies = paper_studies(n=4)
    assert set(studies) == {f"{p}/{c}" for p in PAPER_RANGES
                            for c in ("lenient", "strict", "liftoff")}
    strict = studies["c4/strict"][0]
    assert (strict["failure"] == "immediate_contact").all()  # the foot dips at release
    frame, traj = studies["l4/lenient"]
    assert set(traj["design_id"]) == set(frame["design_id"])
    assert studies["l4/strict"][1] is None
    claims = paper_claims(studies)
    assert len(claims) == 11 + 2 + 11


def _fake_evaluate(columns, base_settings, config, chunk):
    n = len(next(iter(columns.values())))
    y = sum(np.asarray(v) for v in columns.values())
    data = {"design_id": np.arange(n), **columns}
    from strider_jax.core.names import METRIC_NAMES

    data.update({m: y for m in METRIC_NAMES})
    data["failure"] = pd.Categorical(["ok"] * n, dtype=FAILURE_DTYPE)
    return pd.DataFrame(data)


def test_build_report_is_self_contained(grid_frame, studies, tmp_path, monkeypatch, capsys):
    import strider_jax.report.page as report

    monkeypatch.setattr(report, "paper_studies", lambda config, n: studies)
    out = build_report("demo", tmp_path / "r" / "report.html", sobol_n=8, paper_n=6,
                       frame=grid_frame, manifest={"axes": AXES, "precision": "f64"},
                       evaluate=_fake_evaluate, progress=True)
    assert "report: 7/7 stages" in capsys.readouterr().err  # the progress bar, finished
    text = out.read_text()
    assert "overflow-x:auto" in text and text.count("<div class=scroll><table") == text.count(
        "<table")  # every table scrolls sideways instead of running off the page
    assert text.startswith("<!DOCTYPE html>")
    sections = ("Answer", "Paper comparison", "Sweep summary", "Heatmaps",
                "Every pair of swept axes", "Best designs", "Sobol indices")
    where = [text.index(f"<h2>{section}</h2>") for section in sections]
    assert where == sorted(where)  # the answer first, then the paper, then the metadata
    answer = text[where[0]:where[1]]
    assert MODEL_WORDS[sweep_config({}).contact] in answer  # the manifest's (default) model
    assert "nominal margins only" in answer and "margin_clearance" in answer
    imgs = re.findall(r'<img alt="figure" src="data:image/png;base64,([A-Za-z0-9+/=]+)"', text)
    # the best step's strobe, heatmaps, clearance, pairs, three OATs; no front (no valid
    # step in this lenient grid); no Sobol figure: n = 8 gives fewer than MIN_BLOCKS
    # blocks, so no estimate is reliable
    assert len(imgs) == 1 + 3 + 1 + 1 + 3
    assert "no reliable Sobol estimate" in text
    assert all(base64.b64decode(b)[:4] == b"\x89PNG" for b in imgs)
    assert not re.search(r'(src|href)="(?!data:)', text)  # nothing outside the page
    ok = grid_frame[grid_frame["failure"] == "ok"]
    best = ok.loc[ok["cost"].idxmin()]
    best_table = text[text.index("<h2>Best designs</h2>"):text.index("<h2>Sobol indices</h2>")]
    first_row = re.search(r"<tbody>\s*<tr>\s*<td>(\d+)</td>", best_table)
    assert int(first_row.group(1)) == int(best["design_id"])
    paper = text[text.index("<h2>Paper comparison</h2>"):text.index("<h2>Sweep summary</h2>")]
    decisions = re.findall(r"<td class=(yes|no|na)>", paper)
    assert len(decisions) == 11  # the lenient claims (strict studies not run here)
    lead = re.search(r"<li>lenient: (\d+) of 11 claims hold(, (\d+) undecided)? \(", paper)
    assert lead and paper.index(lead.group(0)) < paper.index("<table")  # the summary first
    assert int(lead.group(1)) == decisions.count("yes")
    assert int(lead.group(3) or 0) == decisions.count("na")
    counts = grid_frame["failure"].astype(str).value_counts()
    for label, n in counts.items():
        if n:
            assert f"<td class=l>{label}</td><td>{n}</td>" in text


def test_cli_report_on_a_sweep(tmp_path, capsys):
    from strider_jax.sweep import run_sweep

    spec = tmp_path / "grid.toml"
    spec.write_text("[settings]\ncontact = \"lenient\"\n"
                    "[axes]\nl3 = { values = [0.5, 1.0, 1.5] }\nl4 = { values = [1.2, 1.3, 1.5] }"
                    "\nc4 = { values = [0.2, 0.42] }\n[run]\nchunk = 20\n")
    run_sweep(spec, tmp_path / "out", quiet=True)
    html = tmp_path / "report.html"
    assert main(["report", str(tmp_path / "out"), "--out", str(html), "--sobol-n", "4",
                 "--paper-n", "0"]) == 0
    assert "wrote" in capsys.readouterr().out
    text = html.read_text()
    assert "20 designs sampled (Saltelli, n = 4)" in text and "18 designs" in text
    # strobe first; no front (no valid step in this lenient grid), no Sobol figure (n = 4)
    assert text.count("data:image/png;base64,") == 1 + 3 + 1 + 1
    # --force: the report it wrote above would be refused first (no silent overwrite)
    assert main(["report", str(tmp_path / "out"), "--out", str(html), "--paper-n", "2",
                 "--force"]) == 2
    assert "--paper-n = 2 is invalid" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "out"), "--out", str(html), "--sobol-n", "100",
                 "--force"]) == 2  # refused before any stage runs
    assert "--sobol-n = 100 is invalid; Sobol sampling needs a power of two" in \
        capsys.readouterr().err
    assert main(["report", str(tmp_path / "none"), "--out", str(html), "--force"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_answer_uses_a_robustness_table(grid_frame, tmp_path):
    rows = grid_frame[grid_frame["failure"] == "ok"].head(3)
    robust = rows.assign(p_valid=[0.75, 0.5, 0.25], robust_cost=[1.0, 2.0, 3.0],
                         valid=[True, True, False])
    for m in ("margin_release", "margin_clearance"):
        robust[f"{m}_min"] = robust[m] - 0.01
    robust.attrs.update(samples=8, cvar_alpha=1.0,
                        tolerances={"length": 0.002, "cg": 0.005, "mass": 0.03,
                                    "inertia": 0.1, "k": 0.05, "shank_angle0_deg": 0.5,
                                    "phi0_deg": 0.5, "mu_low": 0.5, "mu_high": 1.0})
    out = build_report("demo", tmp_path / "r.html", sobol_n=0, paper_n=0, frame=grid_frame,
                       manifest={"axes": AXES}, robust=robust, strobe=False)
    text = out.read_text()
    answer = text[text.index("<h2>Answer</h2>"):text.index("<h2>Paper comparison</h2>")]
    first = int(robust["design_id"].iloc[0])
    assert f"Best design: {first}</b>" in answer and "p_valid 0.75" in answer
    assert "fraction of 8 perturbed copies" in answer and "+-2 mm lengths" in answer
    assert "margin_clearance_min" in answer and "data:image" not in answer
    with pytest.raises(ValueError, match="robust_samples = -1 is invalid"):
        build_report("demo", tmp_path / "x.html", frame=grid_frame, manifest={"axes": AXES},
                     robust_samples=-1)
    assert not (tmp_path / "x.html").exists()


def test_the_summary_counts_the_designs_left_out_by_a_rule(grid_frame):
    """The summary's count names the designs a rule left out (a manifest of 144 beside 132
    rows was left unexplained)."""
    from strider_jax.report.page import _summary

    text = _summary(grid_frame, {"n_designs": len(grid_frame) + 12,
                                 "counts": {"invalid": 12}}, AXES)
    assert f"<p>{len(grid_frame)} designs, 3 swept axes; 12 more break a design rule" in text
    assert "break a design rule" not in _summary(grid_frame, {"counts": {"invalid": 0}}, AXES)
