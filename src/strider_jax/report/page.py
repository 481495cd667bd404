"""A one-page, self-contained HTML report of a sweep: the answer first, then the evidence.

The page opens with **the answer**: the best designs (valid steps first) with their
step-quality margins, their robustness to tolerances (``p_valid``, ``robust_cost``, from a
``strider robust`` table or evaluated here, :mod:`strider_jax.analysis.robustness`) and a
strobe picture of the best step; it says which model (contact mode) every number comes from.
Then **the paper comparison** (:mod:`strider_jax.analysis.studies`: the paper's
one-at-a-time studies in the lenient, strict and liftoff contact modes and a table that
checks each of its qualitative claims). Then **the metadata and the sweep itself**: the
manifest, counts per failure code, axis ranges, heatmaps (``p_valid`` and ``robust_cost``
where the sweep has them, the valid region outlined), the corner figure of every pair, the
best designs with their cost terms, Sobol indices over the sweep's box, and a comparison
with sweeps of the same designs under other models. Every figure is embedded as a base64
PNG; the file needs nothing else.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
from collections.abc import Callable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.analysis.studies import (
    PAPER_RANGES,
    Claim,
    fixed_settings,
    paper_claims,
    paper_studies,
    sweep_config,
)
from strider_jax.core.config import Config, Contact, is_integer

__all__ = [
    "MODEL_WORDS",
    "WHY_CLAIMS_DIFFER",
    "build_report",
    "claims_summary",
    "model_name",
]

MODEL_WORDS: dict[Contact, str] = {
    Contact.LIFTOFF: "liftoff contact (the physical model: the swing foot stays on the "
                     "ground until its normal force vanishes)",
    Contact.LENIENT: "lenient contact (the paper-compatible model: the swing foot may pass "
                     "below the floor before touchdown is armed)",
    Contact.STRICT: "strict contact (any dip of the swing foot below the floor fails)",
}
"""How the report names each model (contact mode)."""


_CSS = """
body{font-family:system-ui,Arial,sans-serif;max-width:1200px;margin:2em auto;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
.scroll{overflow-x:auto;max-width:100%}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f2f2f2}td.l,th.l{text-align:left}
.yes{background:#dff0d8}.no{background:#f2dede}.na{background:#f5f5f5}
img{max-width:100%;border:1px solid #eee;margin:.4em 0}
.partial{background:#fcf8e3;border:1px solid #e0c36b;padding:.4em .6em;font-weight:bold}
.note{color:#555;font-size:.9em}
.answer{background:#f7fbff;border:1px solid #cde;padding:.2em 1em}
"""


def _png(fig: Any, dpi: int = 90) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="figure" src="data:image/png;base64,{data}">'


def _table(frame: pd.DataFrame, digits: int = 4) -> str:
    """An HTML table in a box that scrolls sideways when it is wider than the page."""
    return "<div class=scroll>" + frame.to_html(
        index=False, border=0, na_rep="-", float_format=lambda v: f"{v:.{digits}g}") + "</div>"


WHY_CLAIMS_DIFFER: dict[str, str] = {
    "lenient": "the paper's own setting: the released swing foot may pass below the floor "
               "before touchdown is armed",
    "strict": "any dip of the swing foot below the floor fails, so around Table 2 the steps "
              "fail at release and only the paper's failure claims are tested",
    "liftoff": "the physical model: the ground holds the swing foot until its normal force "
               "vanishes, so every swing starts later and from another state than in the "
               "paper, whose trends come from steps whose foot passes through the floor; "
               "around Table 2 (shank vertical at release) the robot tips over instead of "
               "stepping, docs/liftoff.md",
}
"""Why each contact model reproduces the paper's claims as it does (the report's lead)."""


def claims_summary(claims: Sequence[Claim]) -> list[str]:
    """One line per contact model: ``"lenient: 18 of 30 claims hold, 1 undecided (...)"``."""
    lines = []
    for contact in dict.fromkeys(c.contact for c in claims):
        mine = [c for c in claims if c.contact == contact]
        hold = sum(c.reproduced is True for c in mine)
        undecided = sum(c.reproduced is None for c in mine)
        why = WHY_CLAIMS_DIFFER.get(contact, "")
        lines.append(f"{contact}: {hold} of {len(mine)} claims hold"
                     + (f", {undecided} undecided" if undecided else "")
                     + (f" ({why})" if why else ""))
    return lines


def _claims_html(claims: Sequence[Claim]) -> str:
    rows = []
    for c in claims:
        cls, word = {True: ("yes", "yes"), False: ("no", "no"), None: ("na", "undecided")}[
            c.reproduced]
        rows.append(f"<tr><td class=l>{html.escape(c.source)}</td>"
                    f"<td class=l>{html.escape(c.claim)}</td><td>{c.contact}</td>"
                    f"<td class={cls}>{word}</td><td class=l>{html.escape(c.evidence)}</td>"
                    f"<td class=l>{html.escape(c.rule)}</td></tr>")
    head = ("<tr><th class=l>paper</th><th class=l>claim</th><th>contact</th>"
            "<th>reproduced</th><th class=l>evidence (this model)</th>"
            "<th class=l>decision rule</th></tr>")
    return f"<div class=scroll><table>{head}{''.join(rows)}</table></div>"


def _summary(frame: pd.DataFrame, manifest: Mapping[str, Any], axes: Sequence[str]) -> str:
    items = [(k, v) for k, v in manifest.items()
             if isinstance(v, str | int | float | bool) and not isinstance(v, dict)]
    items += [(f"versions.{k}", v) for k, v in (manifest.get("versions") or {}).items()
              if v is not None]  # the code and libraries that computed the sweep
    meta = "".join(f"<tr><th class=l>{html.escape(str(k))}</th><td class=l>"
                   f"{html.escape(str(v))}</td></tr>" for k, v in items)
    counts = frame["failure"].astype(str).value_counts()
    fail = "".join(f"<tr><td class=l>{html.escape(k)}</td><td>{v}</td>"
                   f"<td>{v / len(frame):.1%}</td></tr>" for k, v in counts.items() if v)
    ranges = "".join(f"<tr><td class=l>{a}</td><td>{frame[a].min():.4g}</td>"
                     f"<td>{frame[a].max():.4g}</td><td>{frame[a].nunique()}</td></tr>"
                     for a in axes)
    skipped = int((manifest.get("counts") or {}).get("invalid") or 0)  # left out by rule
    head = (f"<p>{len(frame)} designs, {len(axes)} swept axes"
            + (f"; {skipped} more break a design rule and were not simulated (the spec's "
               "invalid = \"skip\")" if skipped > 0 else "") + ".</p>")
    return (head + f"<div class=scroll><table>{meta}</table></div>"
            "<div class=scroll><table><tr><th class=l>outcome</th><th>designs</th>"
            f"<th>share</th></tr>{fail}</table></div>"
            "<div class=scroll><table><tr><th class=l>axis</th><th>min</th><th>max</th>"
            f"<th>values</th></tr>{ranges}</table></div>")


def _best(frame: pd.DataFrame, axes: Sequence[str], n: int = 10) -> pd.DataFrame:
    """The ``n`` best steps, valid ones first (:func:`strider_jax.tables.frames.best_rows`)."""
    from strider_jax.tables.frames import best_rows

    rows = best_rows(frame, n)
    cols = ["design_id", *axes, "valid", "cost", "cost_ratio", "cost_velocity", "cost_cg",
            "cost_stride", "step_time", "stride", "step_speed", "max_clearance", "impact_vy"]
    return rows[[c for c in cols if c in rows.columns]]


Evaluate = Callable[[dict[str, np.ndarray], dict[str, Any], Config, int], pd.DataFrame]


def build_report(directory: str | Path, out: str | Path, sobol_n: int = 128,
                 paper_n: int = 21, frame: pd.DataFrame | None = None,
                 manifest: Mapping[str, Any] | None = None,
                 evaluate: Evaluate | None = None, max_heatmaps: int = 3,
                 compare: Mapping[str, pd.DataFrame] | None = None,
                 robust: pd.DataFrame | None = None, robust_samples: int = 0,
                 robust_top: int = 5, strobe: bool = True, progress: bool = False,
                 note: str | None = None) -> Path:
    """Write the one-page HTML report of a sweep directory.

    A partial sweep (chunks missing) says so in the page's first line and its title.

    Args:
        directory: sweep results directory (read with ``strider_jax.sweep``).
        out: the HTML file to write.
        sobol_n: base samples of the Sobol analysis over the sweep's box (power of two;
            0 skips it).
        paper_n: designs per paper study (0 skips the paper comparison).
        frame: results table (default: ``strider_jax.sweep.load(directory)``).
        manifest: manifest (default: ``strider_jax.sweep.load_manifest(directory)``).
        evaluate: engine for the Sobol samples (default: the sweep engine's).
        max_heatmaps: cost heatmaps drawn (pairs of the first swept axes).
        compare: ``{model name: results table}`` of other sweeps of the same designs (same
            ``design_id`` and swept values), compared with this one in a section of their
            own; this sweep is the baseline, named by :func:`model_name`.
        robust: a robustness table of this sweep's designs
            (:func:`strider_jax.analysis.robustness.robust_designs`, ``strider robust``'s
            ``robust.parquet``) for the answer.
        robust_samples: without ``robust``: perturbed copies per design to evaluate the
            robustness of the ``robust_top`` best designs here (0: the answer lists the
            nominal margins only).
        robust_top: designs in the answer.
        strobe: draw the strobe picture of the best step (simulates it again).
        progress: show a progress bar over the report's stages (tqdm, on stderr).
        note: the page's first line (default: where ``directory`` is a results folder,
            :func:`strider_jax.sweep.results.partial_note`, None for a complete sweep).

    Returns:
        The path written.

    Raises:
        ValueError: an empty sweep, a bad ``robust_samples``/``robust_top``, or a
            ``compare`` table of other designs; checked before anything is written.
    """
    from strider_jax.plots._common import swept_axes
    from strider_jax.plots.heatmap import heatmap_figure
    from strider_jax.plots.oat import oat_figure
    from strider_jax.plots.pairs import pairs_figure

    if not (is_integer(robust_samples) and robust_samples >= 0):
        raise ValueError(f"robust_samples = {robust_samples!r} is invalid; allowed: an "
                         "integer >= 0 (0 = no robustness evaluation)")
    if not (is_integer(robust_top) and robust_top >= 1):
        raise ValueError(f"robust_top = {robust_top!r} is invalid; allowed: an integer >= 1")
    if frame is None or manifest is None:
        from strider_jax import sweep

        frame = sweep.load(Path(directory)) if frame is None else frame
        manifest = sweep.load_manifest(Path(directory)) if manifest is None else manifest
    manifest = dict(manifest)
    if len(frame) == 0:
        raise ValueError(f"sweep directory {str(directory)!r} holds no results")
    if note is None and (Path(directory) / "manifest.json").is_file():
        from strider_jax.sweep.results import partial_note

        note = partial_note(directory)
    axes = swept_axes(frame, manifest)
    config = sweep_config(manifest)
    models = None
    if compare:
        from strider_jax.analysis.compare import compare_models

        models = compare_models({model_name(directory, manifest): frame, **compare}, axes)
    from tqdm.auto import tqdm

    stages = ["answer", "paper comparison", "heatmaps", "pairs figure", "Sobol indices",
              "models compared", "write"]
    bar = tqdm(total=len(stages), unit="stage", disable=not progress,
               bar_format="report: {n}/{total} stages |{bar}| {elapsed} {desc}")
    started: list[str] = []

    def begin() -> None:
        if started:
            bar.update(1)
        started.append(stages[len(started)])
        bar.set_description_str(started[-1])

    begin()
    parts: list[str] = [*([f"<p class=partial>{html.escape(note)}</p>"] if note else []),
                        f"<h1>STriDER sweep report: {html.escape(str(directory))}</h1>",
                        f"<p class=note>generated {datetime.now(UTC):%Y-%m-%d %H:%M} "
                        "UTC by strider_jax</p>", "<h2>Answer</h2>",
                        _answer_section(frame, axes, config, robust, robust_samples,
                                        robust_top, strobe, directory)]
    begin()
    parts.append("<h2>Paper comparison</h2>")
    if paper_n:
        studies = paper_studies(config, paper_n)
        claims = paper_claims(studies)
        parts.append("<ul>" + "".join(f"<li>{html.escape(line)}</li>"
                                      for line in claims_summary(claims)) + "</ul>")
        parts.append(
            "<p class=note>The paper's one-at-a-time studies re-run around Table 2 "
            f"({paper_n} designs each) in the lenient (paper-compatible), strict and "
            "liftoff (physical) contact modes; the contact column says which model each "
            "verdict comes from; figures: lenient. |impact_vy| is the magnitude of the "
            "(negative) vertical impact velocity. Decision rules: see the last column and "
            "the strider_jax.analysis.studies module.</p>")
        parts.append(_claims_html(claims))
        for p in PAPER_RANGES:
            f, t = studies[f"{p}/lenient"]
            parts.append(_png(oat_figure(f, p, t, axes=[p]), dpi=70))
    else:
        parts.append("<p>skipped</p>")
    parts += ["<h2>Sweep summary</h2>",
              f"<p class=note>Every number below comes from {html.escape(_model(config))}."
              "</p>", _summary(frame, manifest, axes)]
    begin()
    parts.append("<h2>Heatmaps</h2>")
    pairs = list(itertools.combinations(axes, 2))[:max_heatmaps]
    if not pairs:
        parts.append("<p>fewer than two swept axes: no heatmap</p>")
    for x, y in pairs:
        parts.append(_png(heatmap_figure(frame, x, y, "cost", "min", others=axes)))
    if pairs:
        x, y = pairs[0]
        parts.append(_png(heatmap_figure(frame, x, y, "max_clearance", "best", others=axes)))
        for metric, how in (("p_valid", "max"), ("robust_cost", "min")):
            if metric in frame.columns:
                parts.append(_png(heatmap_figure(frame, x, y, metric, how, others=axes)))
    begin()
    if axes:
        parts.append("<h2>Every pair of swept axes</h2>")
        parts.append(_png(pairs_figure(frame, axes, "cost"), dpi=70))
    parts.append("<h2>Best designs</h2>")
    best = _best(frame, axes)
    parts.append(_table(best) if len(best) else "<p>no design succeeded</p>")
    begin()
    parts.append("<h2>Sobol indices</h2>")
    parts.append(_sobol_section(frame, axes, config, sobol_n, evaluate))
    begin()
    if models is not None:
        parts.append("<h2>Models compared</h2>")
        parts.append(_models_section(models))
    body = "\n".join(parts)
    title = "STriDER sweep report" + (" (partial)" if note else "")
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}"
            f"</title><style>{_CSS}</style></head><body>{body}</body></html>")
    begin()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    bar.update(1)
    bar.close()
    return out


def _model(config: Config) -> str:
    return MODEL_WORDS[config.contact]


_MARGINS = ("margin_release", "margin_floor", "margin_clearance", "margin_ahead",
            "margin_upright", "margin_fall", "margin_time")


def _answer_section(frame: pd.DataFrame, axes: Sequence[str], config: Config,
                    robust: pd.DataFrame | None, samples: int, top: int,
                    strobe: bool, directory: str | Path) -> str:
    """The best designs (valid first) with margins, p_valid and the best step's strobe;
    ``samples`` copies each (the sweep spec's ``[tolerances]``, as ``strider robust``)
    where no ``robust`` table is given."""
    from strider_jax.analysis.robustness import best_designs
    from strider_jax.plots._common import valid_mask

    model = _model(config)
    if robust is None and samples:
        from strider_jax.analysis.robustness import robust_designs, spec_tolerances

        robust = robust_designs(frame, config, top, samples,
                                tolerances=spec_tolerances(directory))
    if robust is not None and len(robust):
        rows = robust.head(top)
        s = robust.attrs.get("samples", "?")
        how = (f"p_valid: the fraction of {s} perturbed copies (tolerances "
               f"{_tolerance_words(robust.attrs.get('tolerances'))}) that make a valid step; "
               "robust_cost: their mean Table 1 cost plus the margin penalty of "
               "strider_jax.analysis.robustness" + (f" (CVaR {robust.attrs['cvar_alpha']:g})"
                                       if robust.attrs.get("cvar_alpha", 1.0) < 1 else ""))
        lead = ["p_valid", "robust_cost", "cost", "valid"]
        margins = [m for m in _MARGINS if m in rows] + [f"{m}_min" for m in _MARGINS
                                                      if f"{m}_min" in rows]
    else:
        rows = best_designs(frame, top)
        valid = valid_mask(rows)
        if valid is not None:
            rows = rows.assign(valid=valid)
        how = ("no robustness evaluation (run strider robust, or strider report "
               "--robust-samples S): nominal margins only")
        lead = ["cost", "valid"]
        if "p_valid" in rows:  # the sweep's [robust] table gave every design's robustness
            how = ("p_valid and robust_cost: the sweep's own [robust] table "
                   "(strider_jax.analysis.robustness, every design); nominal margins")
            lead = ["p_valid", "robust_cost", "cost", "valid"]
        margins = [m for m in _MARGINS if m in rows]
    if not len(rows):
        return f"<div class=answer><p>No design makes a step in {html.escape(model)}.</p></div>"
    cols = ["design_id", *[a for a in axes if a in rows], *[c for c in lead if c in rows],
            *margins]
    best = rows.iloc[0]
    is_valid = bool(best["valid"]) if "valid" in rows else None
    verdict = {True: "a valid step", False: "not a valid step (no design of the sweep "
               "makes one)", None: "a step"}[is_valid]
    params = ", ".join(f"{a} = {float(best[a]):.4g}" for a in axes if a in rows)
    head = (f"<p><b>Best design: {int(best['design_id'])}</b> ({params}): {verdict}"
            + (f", p_valid {float(best['p_valid']):.2f}, robust_cost "
               f"{float(best['robust_cost']):.4g}" if "p_valid" in rows else "")
            + f", cost {float(best['cost']):.4g}.</p>"
            f"<p class=note>Model: {html.escape(model)}. Margins: > 0 where each condition "
            "of a valid step holds (docs/model.md), in m, deg (margin_upright) or s "
            "(margin_time); <i>_min</i>: the worst perturbed copy. "
            f"{html.escape(how)}.</p>")
    picture = ""
    if strobe:
        from strider_jax.plots.step import step_figure
        from strider_jax.tables.kinematics import row_design, simulate_frames

        frames = simulate_frames(row_design(best, config.dtype), config)
        picture = (f"<p class=note>The best step (design {int(best['design_id'])}, "
                   f"{html.escape(config.contact.value)} contact):</p>"
                   + _png(step_figure(frames), dpi=80))
    return (f"<div class=answer>{_front_html(frame, axes, robust)}"
            f"<h3>Ranked by the Table 1 cost (one scalarisation)</h3>{_weights_note(frame)}"
            f"{head}{_table(rows[[c for c in cols if c in rows]])}{picture}</div>")


def _weights_note(frame: pd.DataFrame) -> str:
    """The Table 1 cost's weights, shown wherever the cost ranks."""
    weights = [c for c in ("w1", "w2", "w3", "w4") if c in frame]
    if not weights:
        return ""
    w = ", ".join(f"{c} = {float(frame[c].iloc[0]):g}" for c in weights)
    return ("<p class=note>cost: J = w1 (ratio change)^2 + w2 |v_F(T)|^2 + w3 dy_CG^2 + "
            f"w4 (stride - ideal)^2 with {html.escape(w)} (the paper gives no weights: this "
            "ranking is one choice among many; the Pareto front above does not need one).</p>")


def _front_html(frame: pd.DataFrame, axes: Sequence[str], robust: pd.DataFrame | None) -> str:
    """The Pareto front of the valid designs (strider_jax.analysis.front), the trade-off in words
    and the front figure; p_valid joined from ``robust`` where given."""
    from strider_jax.analysis.front import (
        FrontError,
        hypervolume_words,
        pareto_front,
        spread_rows,
        tradeoff_words,
    )
    from strider_jax.plots.front import front_figure

    table = frame
    if robust is not None and len(robust) and "p_valid" in robust:
        extra = robust[["design_id", *[c for c in ("p_valid", "robust_cost") if c in robust]]]
        table = frame.drop(columns=[c for c in extra.columns if c != "design_id"
                                    and c in frame]).merge(extra, on="design_id", how="left")
    try:
        front = pareto_front(table, axes=axes)
    except FrontError as err:
        return f"<h3>Pareto front</h3><p>No front: {html.escape(str(err))}.</p>"
    senses = ", ".join(html.escape(o.text()) for o in front.objectives)
    words = "".join(f"<li>{html.escape(w)}</li>"
                    for w in tradeoff_words(front, also=("p_valid",)))
    if "p_valid" not in front.designs or not front.designs["p_valid"].notna().any():
        words += ("<li>most robust: not known without a robustness table (strider robust "
                  "DIR --out DIR2, then strider report --robust DIR2)</li>")
    unstable = front.n_unstable
    cols = ["design_id", *[o.name for o in front.objectives],
            *[c for c in ("p_valid", "cost") if c in front.designs], *axes]
    shown = spread_rows(front, 12)
    return (f"<h3>Pareto front</h3><p><b>{len(front.designs)} designs are Pareto-optimal</b> "
            f"over {senses} ({html.escape(front.counts_words())}; docs/model.md, Pareto front); "
            f"{html.escape(hypervolume_words(front))}. The trade-off:</p><ul>{words}</ul>"
            + (f"<p class=note>{unstable} front designs end with the CG outside the final "
               "support (stability_margin &lt;= 0): valid steps after which the tripod must "
               "still catch itself.</p>" if unstable else "")
            + f"<p class=note>{len(shown)} of the {len(front.designs)} front designs, spread "
            "along the first objective:</p>"
            + _table(shown[[c for c in dict.fromkeys(cols) if c in shown]])
            + _png(front_figure(front.valid, front.designs, front.objectives), dpi=70))


def _tolerance_words(tol: Mapping[str, Any] | None) -> str:
    if not tol:
        return "default"
    return (f"+-{tol['length'] * 1e3:g} mm lengths, +-{tol['cg'] * 1e3:g} mm CGs, "
            f"+-{tol['mass']:.0%} masses, +-{tol['inertia']:.0%} inertias, +-{tol['k']:.0%} k, "
            f"+-{tol['shank_angle0_deg']:g} deg shank, +-{tol['phi0_deg']:g} deg phi0, "
            f"mu {tol['mu_low']:g}..{tol['mu_high']:g}")


def model_name(directory: str | Path, manifest: Mapping[str, Any]) -> str:
    """A sweep's name in a model comparison: ``"<contact> (<directory name>)"``."""
    return f"{sweep_config(manifest).contact.value} ({Path(directory).name})"


def _models_section(comp: Any) -> str:
    from strider_jax.analysis.compare import UPRIGHT_DEG
    from strider_jax.plots.compare import stepping_fraction_figure

    first = comp.best.groupby("model", sort=False).head(1)
    none = [m for m in comp.outcomes.index if m not in set(first["model"])]
    moves = "".join(f"<li>{html.escape(str(m))}: no design steps</li>" for m in none)
    moves += "".join(
        f"<li>{html.escape(str(r['model']))}: design {int(r['design_id'])}, "
        + ", ".join(f"{a} = {r[a]:.4g}" for a in comp.by_axis)
        + f"; cost {r['cost']:.4g}, step_time {r['step_time']:.4g} s, end lean "
        f"{r['end_lean_deg']:.1f} deg</li>" for _, r in first.iterrows())
    return (f"<p class=note>The same designs under each model; baseline: "
            f"{html.escape(comp.baseline)}. <i>upright</i>: ok and the stance within "
            f"{UPRIGHT_DEG:g} deg of vertical at touchdown.</p>"
            + _table(comp.outcomes.reset_index())
            + "<p>Against the baseline (designs that step in both, only in the other model, "
            "and the baseline's steps lost, by failure code):</p>"
            + _table(comp.transitions.reset_index())
            + f"<p>The best design of each model:</p><ul>{moves}</ul>"
            + _png(stepping_fraction_figure(comp), dpi=80)
            + "<p>Lowest-cost steps of each model:</p>" + _table(comp.best))


def _sobol_section(frame: pd.DataFrame, axes: Sequence[str], config: Config, n: int,
                   evaluate: Evaluate | None) -> str:
    """Sobol indices where the estimates are reliable: the margins and the validity and
    failure indicators (defined for every design, every sample counts); the step metrics
    only where enough Saltelli blocks hold no failed design, else one line says so."""
    from strider_jax.analysis.sensitivity import Box, sobol_analysis, sobol_indices
    from strider_jax.plots.sensitivity import sobol_figure

    if not n:
        return "<p>skipped</p>"
    if not axes:
        return "<p>no swept axes: no Sobol indices</p>"
    low = tuple(float(frame[a].min()) for a in axes)
    high = tuple(float(frame[a].max()) for a in axes)
    box = Box(tuple(axes), low, high)
    margins = [m for m in _MARGINS]
    result, sample = sobol_analysis(box, n, fixed_settings(frame, axes), config, margins,
                                    failed="penalty", evaluate=evaluate, chunk=4096)
    tables = [result.table()]
    if "valid" in sample:  # the validity indicator: 'failed' of a table where invalid fails
        relabel = sample.assign(failure=np.where(sample["valid"].fillna(False).to_numpy(bool),
                                                 "ok", "fell"))
        validity = sobol_indices(box, relabel, n, [], failed="penalty").table()
        if len(validity):
            tables.append(validity.assign(output=validity["output"].replace("failed",
                                                                            "invalid")))
    metrics = ["step_time", "stride", "max_clearance", "impact_vy"]
    steps = sobol_indices(box, sample, n, metrics, failed="drop-blocks")
    reliable = [m for m in metrics if m in steps.indices and steps.indices[m].reliable]
    if reliable:
        table = steps.table()
        tables.append(table[table["output"].isin(reliable)])
    tables = [t for t in tables if len(t)]
    table = pd.concat(tables, ignore_index=True) if tables else pd.DataFrame(
        {"output": [], "reliable": []})
    table = table[table["reliable"].astype(bool)]
    shown = list(dict.fromkeys(table["output"]))
    unreliable = [m for m in metrics if m not in reliable]
    failed = sample["failure"].astype(str).to_numpy() != "ok"
    if "invalid" in sample:
        failed |= sample["invalid"].to_numpy(bool)
    blocks = int((~failed.reshape(n, -1).any(axis=1)).sum())  # blocks without a failure
    lines = (f"<p>Not shown: {', '.join(unreliable)}: only {blocks} of {n} Saltelli blocks "
             "hold no failed design, too few for a reliable estimate (a step metric is "
             "undefined where the step fails).</p>" if unreliable else "")
    hidden = sorted({*result.skipped, *(o for o in margins if o in result.indices
                                         and not result.indices[o].reliable)})
    if hidden:
        why = {o: result.skipped.get(o, "too few blocks hold a value, or vary") for o in hidden}
        lines += ("<p>Not estimated: " + "; ".join(f"{o} ({html.escape(r)})"
                                                  for o, r in why.items()) + ".</p>")
    note = (f"<p class=note>{result.n_designs} designs sampled (Saltelli, n = {n}) over the "
            f"sweep's box, {result.n_failed} failed. Shown where reliable: the margins of a "
            "valid step (every block whose designs were all simulated) and the indicators "
            "'failed' and 'invalid' (1 - valid), defined for every design (reliable where "
            "they vary in at least 16 blocks); a step metric only where at least a quarter "
            f"of the blocks (and 16) hold no failed design. Intervals: "
            f"{result.conf_level:.0%} bootstrap.</p>")
    if not shown:
        return note + lines + (f"<p>no reliable Sobol estimate: n = {n} gives fewer than "
                               "16 Saltelli blocks, or no output varies over the box; "
                               "raise --sobol-n</p>")
    return (note + lines + _png(sobol_figure(table, shown[:8], result.conf_level), dpi=80)
            + _table(table, 3))
