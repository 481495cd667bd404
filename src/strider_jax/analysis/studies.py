"""The paper's parametric study re-run around Table 2, and its qualitative claims decided.

:func:`paper_studies` re-runs the paper's one-at-a-time studies (l3 in [0.5, 1.5] m,
l4 in [0.5, 1.5] m, c4 in [0, 0.75] m, every other parameter at Table 2) in the three
contact modes: ``lenient`` (paper-compatible: the foot may pass below the ground before
touchdown is armed), ``strict`` (any such dip fails) and ``liftoff`` (the foot stays on
the ground until its normal force vanishes). :func:`paper_claims` decides each claim over
the successful designs of a study (``rho``: Spearman rank correlation of the metric with
the parameter):

- *increases* / *decreases*: ``rho >= RHO`` / ``rho <= -RHO`` (:data:`RHO` = 0.5);
- *fairly constant* / *insensitive*: relative range ``(max - min) / |mean|`` at most
  :data:`CONSTANT_REL` = 0.15 / :data:`INSENSITIVE_REL` = 0.25;
- *decreases slightly*: decreases, with a relative range at most :data:`SLIGHT_REL` = 0.5;
- *fails below X (the foot immediately impacts the ground)*: every design below X fails
  with ``immediate_contact`` and the smallest successful value is within one grid step
  of X (failures above X are listed in the evidence, not held against the claim).

Vertical impact velocity is compared by magnitude, ``|impact_vy|`` (it is negative).
Also here: :func:`sweep_config` (the Config a sweep manifest records) and
:func:`fixed_settings` (a sweep's constant parameters), used by the studies and the report.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from strider_jax.core.config import Config, is_integer
from strider_jax.core.failure import Failure
from strider_jax.core.params import PAPER_BOX, PARAM_NAMES, rod_inertia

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
"""Contact modes of the paper comparison (:class:`~strider_jax.core.config.Contact`)."""

PAPER_RANGES: dict[str, tuple[float, float]] = PAPER_BOX
"""The paper's one-at-a-time ranges (its optimisation ranges, :data:`PAPER_BOX`) [m]."""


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


def sweep_config(manifest: Mapping[str, Any]) -> Config:
    """The :class:`Config` a sweep manifest records (its top level and ``"config"``,
    :meth:`Config.from_dict`), with the engine left to the new simulation (``auto``: the
    XLA loop where it keeps trajectories)."""
    nested = manifest.get("config") if isinstance(manifest.get("config"), dict) else {}
    return Config.from_dict({**manifest, **nested}).replace(engine="auto")


def fixed_settings(frame: pd.DataFrame, axes: Sequence[str]) -> dict[str, float]:
    """Design parameters that are constant in a sweep and differ from the defaults.

    Rod inertias that follow the constant lengths and masses are left to the formula.
    """
    from strider_jax.core.design import default_design, design_to_columns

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
            rod = rod_inertia(frame[f"m{n}"], frame[f"l{n}"], frame["inertia_scale"]).iloc[0]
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
        contacts: contact modes to run (:class:`~strider_jax.core.config.Contact` values).

    Returns:
        ``{"<param>/<contact>": (results table, long trajectories or None)}``.
    """
    from strider_jax.core.design import default_design, design_from_columns, design_to_columns
    from strider_jax.physics.simulate import simulate
    from strider_jax.tables.frames import results_frame

    if not (is_integer(n) and n >= 3):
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
            from strider_jax.tables.kinematics import trajectory_frame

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
    ranges = _success_runs(frame, param, lo, hi)
    if len(ranges) > 1:  # the successes form separate ranges: the trend is decided in each
        runs = [r for r in ranges if len(r) >= 3]
        rule += "; in each separate range of 3 or more successful designs"
        if not runs:
            return Claim(source, claim, contact, None, ev + f"; {len(ranges)} separate "
                         "ranges of successes, none of 3 designs", rule)
        rhos = [_spearman(r[param].to_numpy(float), np.abs(r[metric].to_numpy(float))
                          if magnitude else r[metric].to_numpy(float)) for r in runs]
        ok = all(np.isfinite(v) and v * sign >= RHO for v in rhos) and (
            not slight or rel <= SLIGHT_REL)
        ev += "; separate ranges of successes: " + ", ".join(
            f"{param} in [{r[param].min():g}, {r[param].max():g}] m rho = {v:+.2f}"
            for r, v in zip(runs, rhos, strict=True)) + (
            f" ({len(ranges) - len(runs)} shorter left out)" if len(ranges) > len(runs)
            else "")
    return Claim(source, claim, contact, ok, ev, rule)


def _success_runs(frame: pd.DataFrame, param: str, lo: float, hi: float
                  ) -> list[pd.DataFrame]:
    """The ok designs in ``[lo, hi]`` split where a failed design lies between two (the
    study's successes may form separate ranges: one trend pooled over two regimes can
    have the other sign than each)."""
    inside = frame[(frame[param] >= lo - 1e-12) & (frame[param] <= hi + 1e-12)]
    ok = inside["failure"].astype(str) == "ok"
    levels = ok.groupby(inside[param]).all()  # a value with a failed design ends a range
    runs, current = [], []
    for value, good in [*levels.items(), (None, False)]:
        if good:
            current.append(value)
        elif current:
            rows = inside[inside[param].isin(current) & ok]
            runs.append(rows.sort_values(param, kind="stable"))
            current = []
    return runs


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
    if contact != "strict":  # the claim's failure is one this contact mode cannot have
        held = "is held by" if contact == "liftoff" else "passes through"
        return Claim(source, claim, contact, None,
                     f"{contact} contact has no immediate_contact (its swing foot {held} "
                     f"the floor): strict contact decides this claim; {ev}", rule)
    if not ok.any():
        return Claim(source, claim, contact, None,
                     f"every design fails: no threshold to place; {ev}", rule)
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
