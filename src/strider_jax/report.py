"""A one-page, self-contained HTML report of a sweep, with the paper comparison.

The page holds: the sweep summary (manifest, counts per failure code, axis ranges), cost
heatmaps over pairs of swept axes, the corner figure of every pair, the best designs
with their cost terms, Sobol indices over the sweep's box, and a table that checks each
qualitative claim of the paper's parametric study against this model, with the numbers
that decide it. Every figure is embedded as a base64 PNG; the file needs nothing else.

The paper comparison re-runs the paper's one-at-a-time studies (l3 in [0.5, 1.5] m,
l4 in [0.5, 1.5] m, c4 in [0, 0.75] m, every other parameter at Table 2) in the three
contact modes: ``lenient`` (paper-compatible: the foot may pass below the ground before
touchdown is armed), ``strict`` (any such dip fails) and ``liftoff`` (the foot stays on
the ground until its normal force vanishes). Decision rules, over the successful designs
of a study (``rho``: Spearman rank correlation of the metric with the parameter):

- *increases* / *decreases*: ``rho >= RHO`` / ``rho <= -RHO`` (:data:`RHO` = 0.5);
- *fairly constant* / *insensitive*: relative range ``(max - min) / |mean|`` at most
  :data:`CONSTANT_REL` = 0.15 / :data:`INSENSITIVE_REL` = 0.25;
- *decreases slightly*: decreases, with a relative range at most :data:`SLIGHT_REL` = 0.5;
- *fails below X (the foot immediately impacts the ground)*: every design below X fails
  with ``immediate_contact`` and the smallest successful value is within one grid step
  of X (failures above X are listed in the evidence, not held against the claim).

Vertical impact velocity is compared by magnitude, ``|impact_vy|`` (it is negative).
"""

from __future__ import annotations

import base64
import html
import io
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.config import Config
from strider_jax.design import PARAM_NAMES, default_design, design_to_columns
from strider_jax.failure import Failure
from strider_jax.table import ok_mask

__all__ = [
    "RHO",
    "CONSTANT_REL",
    "INSENSITIVE_REL",
    "SLIGHT_REL",
    "PAPER_RANGES",
    "CONTACTS",
    "Claim",
    "sweep_config",
    "fixed_settings",
    "paper_studies",
    "paper_claims",
    "build_report",
    "model_name",
]

RHO = 0.5
"""|Spearman rho| above which a trend counts as increasing or decreasing."""
CONSTANT_REL = 0.15
"""Largest relative range of a 'fairly constant' quantity."""
INSENSITIVE_REL = 0.25
"""Largest relative range of an 'insensitive' quantity."""
SLIGHT_REL = 0.5
"""Largest relative range of a 'slight' decrease."""

CONTACTS: tuple[str, ...] = ("lenient", "strict", "liftoff")
"""Contact modes of the paper comparison (:class:`~strider_jax.config.Contact`)."""

PAPER_RANGES: dict[str, tuple[float, float]] = {"l3": (0.5, 1.5), "l4": (0.5, 1.5),
                                                 "c4": (0.0, 0.75)}
"""The paper's one-at-a-time ranges (its optimisation ranges) [m]."""


@dataclass(frozen=True)
class Claim:
    """One qualitative claim of the paper and whether this model reproduces it.

    Attributes:
        source: where the paper says it (figure or section).
        claim: the claim, in words.
        contact: contact mode of the evidence.
        reproduced: True / False, or None where the data cannot decide.
        evidence: the numbers that decide it.
        rule: the decision rule applied.
    """

    source: str
    claim: str
    contact: str
    reproduced: bool | None
    evidence: str
    rule: str


# --------------------------------------------------------------------------- helpers


_MANIFEST_CONFIG = ("dt", "t_max", "contact", "control_hold", "precision", "block_size",
                    "failure_penalty")


def sweep_config(manifest: Mapping[str, Any]) -> Config:
    """The :class:`Config` a sweep manifest records (its top level and ``"config"``)."""
    nested = manifest.get("config") if isinstance(manifest.get("config"), dict) else {}
    source = {**manifest, **nested}
    return Config(**{k: source[k] for k in _MANIFEST_CONFIG if k in source})


def fixed_settings(frame: pd.DataFrame, axes: Sequence[str]) -> dict[str, float]:
    """Design parameters that are constant in a sweep and differ from the defaults.

    Rod inertias that follow the constant lengths and masses are left to the formula.
    """
    defaults = {k: float(v) for k, v in design_to_columns(default_design()).items()}
    fixed: dict[str, float] = {}
    for name in PARAM_NAMES:
        if name in axes or name not in frame.columns or frame[name].nunique() != 1:
            continue
        value = float(frame[name].iloc[0])
        if name.startswith("I") or np.isclose(value, defaults[name], rtol=1e-12, atol=0.0):
            continue
        fixed[name] = value
    for name in PARAM_NAMES:
        if name.startswith("I") and name in frame.columns and frame[name].nunique() == 1:
            n = name[1:]
            rod = (frame["inertia_scale"] * frame[f"m{n}"] * frame[f"l{n}"] ** 2 / 12.0).iloc[0]
            if not np.isclose(float(frame[name].iloc[0]), float(rod), rtol=1e-9):
                fixed[name] = float(frame[name].iloc[0])
    return fixed


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if len(x) < 3 or np.ptp(y) == 0.0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def _rel_range(y: np.ndarray) -> float:
    mean = float(np.mean(np.abs(y)))
    return float(np.ptp(y) / mean) if mean > 0 else float("nan")


def _fmt_points(x: np.ndarray, y: np.ndarray, name: str, metric: str, unit: str) -> str:
    i, j = int(np.argmin(x)), int(np.argmax(x))
    return (f"{metric} {y[i]:.4g} {unit} at {name} = {x[i]:g} m, {y[j]:.4g} {unit} at "
            f"{name} = {x[j]:g} m")


# --------------------------------------------------------------------------- paper


def paper_studies(config: Config | None = None, n: int = 21, trajectories: bool = True,
                  contacts: Sequence[str] = CONTACTS,
                  ) -> dict[str, tuple[pd.DataFrame, Any]]:
    """Run the paper's one-at-a-time studies around Table 2, in each contact mode.

    Args:
        config: settings (dt, t_max, precision); contact is set per study.
        n: designs per study (evenly spaced over :data:`PAPER_RANGES`), >= 3.
        trajectories: keep the lenient studies' trajectories (for the figures).
        contacts: contact modes to run (:class:`~strider_jax.config.Contact` values).

    Returns:
        ``{"<param>/<contact>": (results table, long trajectories or None)}``.
    """
    from strider_jax.design import design_from_columns
    from strider_jax.simulate import simulate
    from strider_jax.table import results_frame

    if not (isinstance(n, int) and n >= 3):
        raise ValueError(f"n = {n!r} is invalid; the paper studies need an int >= 3")
    config = config or Config()
    params = list(PAPER_RANGES)
    values = {p: np.linspace(*PAPER_RANGES[p], n) for p in params}
    base = design_to_columns(default_design(config.dtype))
    cols = {p: np.concatenate([values[q] if q == p else np.full(n, float(base[p]))
                               for q in params]) for p in params}
    design = design_from_columns(cols, n * len(params), dtype=config.dtype)
    ids = np.arange(n * len(params))
    out: dict[str, tuple[pd.DataFrame, Any]] = {}
    for contact in contacts:
        keep = trajectories and contact == "lenient"
        cfg = config.replace(contact=contact, save_trajectory=keep)
        sol = simulate(design, cfg)
        frame = results_frame(design, sol.result, design_id=ids)
        traj = None
        if keep:
            from strider_jax.plots.step import trajectory_frame

            traj = trajectory_frame(design, sol, design_id=ids)
        for k, p in enumerate(params):
            part = frame.iloc[k * n:(k + 1) * n].reset_index(drop=True)
            tpart = None if traj is None else traj[traj["design_id"].isin(part["design_id"])]
            out[f"{p}/{contact}"] = (part, tpart)
    return out


def _ok(frame: pd.DataFrame, param: str, lo: float = -np.inf,
        hi: float = np.inf) -> pd.DataFrame:
    rows = frame[(frame["failure"].astype(str) == "ok") & (frame[param] >= lo - 1e-12)
                 & (frame[param] <= hi + 1e-12)]
    return rows.sort_values(param)


def _trend(frame: pd.DataFrame, param: str, metric: str, sign: int, source: str, claim: str,
           contact: str, lo: float = -np.inf, hi: float = np.inf, magnitude: bool = False,
           slight: bool = False) -> Claim:
    rows = _ok(frame, param, lo, hi)
    name = f"|{metric}|" if magnitude else metric
    unit = "m/s" if "v" in metric else ("s" if "time" in metric else "m")
    rule = (f"Spearman rho({name}, {param}) {'>=' if sign > 0 else '<='} "
            f"{'+' if sign > 0 else '-'}{RHO}" + (f", relative range <= {SLIGHT_REL}"
                                                   if slight else ""))
    if len(rows) < 3:
        return Claim(source, claim, contact, None,
                     f"only {len(rows)} successful design(s) in range", rule)
    x = rows[param].to_numpy(float)
    y = rows[metric].to_numpy(float)
    y = np.abs(y) if magnitude else y
    rho = _spearman(x, y)
    ok = bool(rho * sign >= RHO) if np.isfinite(rho) else False
    rel = _rel_range(y)
    if slight:
        ok = ok and rel <= SLIGHT_REL
    ev = (f"rho = {rho:+.2f} over {len(rows)} ok designs ({param} in [{x.min():g}, "
          f"{x.max():g}] m); {_fmt_points(x, y, param, name, unit)}"
          + (f"; relative range {rel:.2f}" if slight else "") + _dip(rows))
    return Claim(source, claim, contact, ok, ev, rule)


def _dip(rows: pd.DataFrame) -> str:
    """The deepest pre-arming dip of the swing foot among the designs used."""
    if "initial_penetration" not in rows or not len(rows):
        return ""
    return (f"; the foot dips up to {rows['initial_penetration'].max():.3g} m below ground "
            "before touchdown is armed")


def _flat(frame: pd.DataFrame, param: str, metric: str, limit: float, source: str,
          claim: str, contact: str, lo: float, hi: float, magnitude: bool = False) -> Claim:
    rows = _ok(frame, param, lo, hi)
    name = f"|{metric}|" if magnitude else metric
    rule = f"relative range (max - min) / |mean| of {name} <= {limit}"
    if len(rows) < 2:
        return Claim(source, claim, contact, None,
                     f"only {len(rows)} successful design(s) in range", rule)
    y = rows[metric].to_numpy(float)
    y = np.abs(y) if magnitude else y
    rel = _rel_range(y)
    x = rows[param].to_numpy(float)
    ev = (f"relative range {rel:.2f} over {len(rows)} ok designs ({param} in [{x.min():g}, "
          f"{x.max():g}] m): {name} from {y.min():.4g} to {y.max():.4g}" + _dip(rows))
    return Claim(source, claim, contact, bool(rel <= limit), ev, rule)


def _codes(labels: np.ndarray) -> str:
    counts = pd.Series(labels).value_counts()
    return ", ".join(f"{k} x{v}" for k, v in counts.items()) or "none"


def _threshold(frame: pd.DataFrame, param: str, x0: float, source: str, claim: str,
               contact: str) -> Claim:
    x = frame[param].to_numpy(float)
    labels = frame["failure"].astype(str).to_numpy()
    ok = labels == Failure.OK.label
    levels = np.unique(x)
    step = float(np.min(np.diff(levels))) if len(levels) > 1 else 0.0
    rule = (f"every design with {param} < {x0:g} m fails by immediate_contact, and the "
            f"smallest successful {param} lies within one grid step ({step:.3g} m) of "
            f"{x0:g} m")
    below = x < x0 - 1e-12
    ev = (f"{param} < {x0:g} m: {int((~ok[below]).sum())}/{int(below.sum())} fail "
          f"({_codes(labels[below & ~ok])}); {param} >= {x0:g} m: "
          f"{int(ok[~below].sum())}/{int((~below).sum())} succeed"
          + (f" (failures: {_codes(labels[~below & ~ok])})" if (~ok[~below]).any() else ""))
    if not ok.any():
        return Claim(source, claim, contact, False, f"every design fails; {ev}", rule)
    first_ok = float(x[ok].min())
    ev += f"; smallest successful {param} = {first_ok:g} m"
    reproduced = bool(below.any() and np.all(labels[below] == Failure.IMMEDIATE_CONTACT.label)
                      and abs(first_ok - x0) <= step + 1e-9)
    return Claim(source, claim, contact, reproduced, ev, rule)


def paper_claims(studies: Mapping[str, tuple[pd.DataFrame, Any]]) -> list[Claim]:
    """Decide each claim of the paper's parametric study (see the module doc).

    Args:
        studies: as returned by :func:`paper_studies`. For each contact mode present
            (``<param>/<contact>`` for l3, l4 and c4) the failure claims are decided; the
            trend claims for ``lenient`` and ``liftoff`` (in ``strict`` every step fails
            at release, see the module doc).
    """
    out: list[Claim] = []
    for contact in CONTACTS:
        if f"l3/{contact}" not in studies:
            continue
        l3 = studies[f"l3/{contact}"][0]
        l4 = studies[f"l4/{contact}"][0]
        c4 = studies[f"c4/{contact}"][0]
        if contact != "strict":
            out += [
                _trend(l3, "l3", "max_clearance", -1, "Fig. 8",
                       "max foot clearance decreases as l3 increases", contact),
                _trend(l3, "l3", "clearance_peak_time", -1, "Fig. 8",
                       "the clearance peak occurs earlier as l3 increases", contact),
                _trend(l3, "l3", "impact_vy", -1, "Fig. 9",
                       "|impact vertical velocity| increases as l3 decreases, l3 in "
                       "[0.5, 0.9] m", contact, 0.5, 0.9, magnitude=True),
                _trend(l3, "l3", "impact_vy", -1, "Fig. 9",
                       "|impact vertical velocity| decreases slightly as l3 increases, l3 "
                       "in [0.9, 1.5] m", contact, 0.9, 1.5, magnitude=True, slight=True),
                _trend(l4, "l4", "max_clearance", -1, "Fig. 10",
                       "max foot clearance decreases as l4 increases, l4 in [1.1, 1.5] m",
                       contact, 1.1, 1.5),
                _flat(l4, "l4", "clearance_peak_time", CONSTANT_REL, "Fig. 10",
                      "the timing of the clearance peak stays fairly constant, l4 in "
                      "[1.1, 1.5] m", contact, 1.1, 1.5),
                _flat(l4, "l4", "impact_vy", INSENSITIVE_REL, "Fig. 11",
                      "the impact vertical velocity is insensitive to l4, l4 in [1.1, 1.5] m",
                      contact, 1.1, 1.5, magnitude=True),
                _trend(c4, "c4", "max_clearance", +1, "Fig. 12",
                       "max foot clearance increases as c4 increases", contact),
                _trend(c4, "c4", "impact_vy", +1, "Fig. 13",
                       "|impact vertical velocity| increases as c4 increases", contact,
                       magnitude=True),
            ]
        out += [
            _threshold(l4, "l4", 1.1, "Sec. l4", "the step fails for l4 < 1.1 m (the swing "
                       "foot immediately impacts the ground)", contact),
            _threshold(c4, "c4", 0.15, "Sec. c4", "the step fails for c4 < 0.15 m (the swing "
                       "foot immediately impacts the ground)", contact),
        ]
    return out


# --------------------------------------------------------------------------- HTML

_CSS = """
body{font-family:system-ui,Arial,sans-serif;max-width:1200px;margin:2em auto;color:#222}
h1{font-size:1.6em}h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:1.6em}
table{border-collapse:collapse;font-size:.85em;margin:.6em 0}
td,th{border:1px solid #ccc;padding:.25em .5em;text-align:right}
th{background:#f2f2f2}td.l,th.l{text-align:left}
.yes{background:#dff0d8}.no{background:#f2dede}.na{background:#f5f5f5}
img{max-width:100%;border:1px solid #eee;margin:.4em 0}
.note{color:#555;font-size:.9em}
"""


def _png(fig: Any, dpi: int = 90) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    data = base64.b64encode(buf.getvalue()).decode("ascii")
    return f'<img alt="figure" src="data:image/png;base64,{data}">'


def _table(frame: pd.DataFrame, digits: int = 4) -> str:
    return frame.to_html(index=False, border=0, na_rep="-",
                         float_format=lambda v: f"{v:.{digits}g}")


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
    return f"<table>{head}{''.join(rows)}</table>"


def _summary(frame: pd.DataFrame, manifest: Mapping[str, Any], axes: Sequence[str]) -> str:
    items = [(k, v) for k, v in manifest.items()
             if isinstance(v, str | int | float | bool) and not isinstance(v, dict)]
    meta = "".join(f"<tr><th class=l>{html.escape(str(k))}</th><td class=l>"
                   f"{html.escape(str(v))}</td></tr>" for k, v in items)
    counts = frame["failure"].astype(str).value_counts()
    fail = "".join(f"<tr><td class=l>{html.escape(k)}</td><td>{v}</td>"
                   f"<td>{v / len(frame):.1%}</td></tr>" for k, v in counts.items() if v)
    ranges = "".join(f"<tr><td class=l>{a}</td><td>{frame[a].min():.4g}</td>"
                     f"<td>{frame[a].max():.4g}</td><td>{frame[a].nunique()}</td></tr>"
                     for a in axes)
    return (f"<p>{len(frame)} designs, {len(axes)} swept axes.</p>"
            f"<table>{meta}</table>"
            "<table><tr><th class=l>outcome</th><th>designs</th><th>share</th></tr>"
            f"{fail}</table>"
            "<table><tr><th class=l>axis</th><th>min</th><th>max</th><th>values</th></tr>"
            f"{ranges}</table>")


def _best(frame: pd.DataFrame, axes: Sequence[str], n: int = 10) -> pd.DataFrame:
    ok = frame[ok_mask(frame)]
    cols = ["design_id", *axes, "cost", "cost_ratio", "cost_velocity", "cost_cg",
            "cost_stride", "step_time", "stride", "step_speed", "max_clearance", "impact_vy"]
    return ok.nsmallest(n, "cost")[[c for c in cols if c in ok.columns]]


Evaluate = Callable[[dict[str, np.ndarray], dict[str, Any], Config, int], pd.DataFrame]


def build_report(directory: str | Path, out: str | Path, sobol_n: int = 128,
                 paper_n: int = 21, frame: pd.DataFrame | None = None,
                 manifest: Mapping[str, Any] | None = None,
                 evaluate: Evaluate | None = None, max_heatmaps: int = 3,
                 compare: Mapping[str, pd.DataFrame] | None = None) -> Path:
    """Write the one-page HTML report of a sweep directory.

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

    Returns:
        The path written.

    Raises:
        ValueError: an empty sweep, or a ``compare`` table of other designs.
    """
    from strider_jax.plots._common import swept_axes
    from strider_jax.plots.heatmap import heatmap_figure
    from strider_jax.plots.oat import oat_figure
    from strider_jax.plots.pairs import pairs_figure

    if frame is None or manifest is None:
        from strider_jax import sweep

        frame = sweep.load(Path(directory)) if frame is None else frame
        manifest = sweep.load_manifest(Path(directory)) if manifest is None else manifest
    manifest = dict(manifest)
    if len(frame) == 0:
        raise ValueError(f"sweep directory {str(directory)!r} holds no results")
    axes = swept_axes(frame, manifest)
    config = sweep_config(manifest)
    models = None
    if compare:
        from strider_jax.compare import compare_models

        models = compare_models({model_name(directory, manifest): frame, **compare}, axes)
    parts: list[str] = [f"<h1>STriDER sweep report: {html.escape(str(directory))}</h1>",
                        f"<p class=note>generated {datetime.now(UTC):%Y-%m-%d %H:%M} "
                        "UTC by strider_jax</p>", "<h2>Sweep summary</h2>",
                        _summary(frame, manifest, axes)]
    parts.append("<h2>Heatmaps</h2>")
    pairs = list(itertools.combinations(axes, 2))[:max_heatmaps]
    if not pairs:
        parts.append("<p>fewer than two swept axes: no heatmap</p>")
    for x, y in pairs:
        parts.append(_png(heatmap_figure(frame, x, y, "cost", "min", others=axes)))
    if pairs:
        x, y = pairs[0]
        parts.append(_png(heatmap_figure(frame, x, y, "max_clearance", "best", others=axes)))
    if axes:
        parts.append("<h2>Every pair of swept axes</h2>")
        parts.append(_png(pairs_figure(frame, axes, "cost"), dpi=70))
    parts.append("<h2>Best designs</h2>")
    best = _best(frame, axes)
    parts.append(_table(best) if len(best) else "<p>no design succeeded</p>")
    parts.append("<h2>Sobol indices</h2>")
    parts.append(_sobol_section(frame, axes, config, sobol_n, evaluate))
    parts.append("<h2>Paper comparison</h2>")
    if paper_n:
        studies = paper_studies(config, paper_n)
        parts.append(
            "<p class=note>The paper's one-at-a-time studies re-run around Table 2 "
            f"({paper_n} designs each) in the lenient (paper-compatible), strict and "
            "liftoff contact modes; figures: lenient. |impact_vy| is the magnitude of the "
            "(negative) vertical impact velocity. Decision rules: see the last column and "
            "the strider_jax.report module.</p>")
        parts.append(_claims_html(paper_claims(studies)))
        for p in PAPER_RANGES:
            f, t = studies[f"{p}/lenient"]
            parts.append(_png(oat_figure(f, p, t, axes=[p]), dpi=70))
    else:
        parts.append("<p>skipped</p>")
    if models is not None:
        parts.append("<h2>Models compared</h2>")
        parts.append(_models_section(models))
    body = "\n".join(parts)
    page = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>STriDER sweep report"
            f"</title><style>{_CSS}</style></head><body>{body}</body></html>")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(page)
    return out


def model_name(directory: str | Path, manifest: Mapping[str, Any]) -> str:
    """A sweep's name in a model comparison: ``"<contact> (<directory name>)"``."""
    return f"{sweep_config(manifest).contact.value} ({Path(directory).name})"


def _models_section(comp: Any) -> str:
    from strider_jax.compare import UPRIGHT_DEG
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
    from strider_jax.plots.sensitivity import sobol_figure
    from strider_jax.sensitivity import Box, sobol_analysis

    if not n:
        return "<p>skipped</p>"
    if not axes:
        return "<p>no swept axes: no Sobol indices</p>"
    low = tuple(float(frame[a].min()) for a in axes)
    high = tuple(float(frame[a].max()) for a in axes)
    box = Box(tuple(axes), low, high)
    outputs = ["cost", "step_time", "stride", "max_clearance", "impact_vy"]
    result, _ = sobol_analysis(box, n, fixed_settings(frame, axes), config, outputs,
                               evaluate=evaluate, chunk=4096)
    table = result.table()
    shown = [o for o in ("failed", *outputs) if o in result.indices]
    note = (f"<p class=note>{result.n_designs} designs sampled (Saltelli, n = {n}) over the "
            f"sweep's box, {result.n_failed} failed. Failed designs: the cost keeps its "
            "failure penalty; every other metric drops each Saltelli block holding a failed "
            "design (blocks used per output below); 'failed' is the failure indicator over "
            f"every sample. Intervals: {result.conf_level:.0%} bootstrap. Rows with "
            "reliable = False rest on fewer than a quarter of the blocks (or fewer than "
            "16): read them as noise.</p>")
    skipped = "".join(f"<li>{html.escape(k)}: {html.escape(v)}</li>"
                      for k, v in result.skipped.items())
    return (note + _png(sobol_figure(table, shown, result.conf_level), dpi=80)
            + _table(table, 3) + (f"<ul>{skipped}</ul>" if skipped else ""))
