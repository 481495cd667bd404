"""The Pareto front of valid steps: objectives, non-dominated sets, hypervolume.

The paper ranks designs by one weighted sum of its Table 1 criteria, with weights it does
not give (:mod:`strider_jax.cost`, unit weights). The honest answer is the set of valid
designs none of which is better than another in every criterion, over objectives taken
from the same criteria (docs/model.md, *Pareto front*):

=========================  =====  ==========================================  =========
objective                  sense  Table 1 criterion                           reference
=========================  =====  ==========================================  =========
``stride``                 max    stride length (the step's progress) [m]     0 m
``impact_speed``           min    foot velocity at the end of the step [m/s]  6 m/s
``cg_height_change_abs``   min    CG height unchanged, ``|dy_CG|`` [m]        0.25 m
``stability_margin``       max    stance width/height: the final tripod must  0 m
                                  stand (static stability margin) [m]
=========================  =====  ==========================================  =========

Any numeric column of a results table is an objective too (``NAME:min`` or ``NAME:max``),
as are the derived columns :data:`DERIVED` and, with a robustness table, ``p_valid`` and
``robust_cost``.

Non-dominance and the hypervolume come from ``moocore`` (``is_nondominated``,
``hypervolume``), on the objectives in minimisation form (``max`` objectives negated).
The hypervolume's reference point is fixed per objective and sense (:data:`REFERENCE_POINT`,
in the objective's own unit: the worst value that still counts), so two fronts over the
same objectives are comparable; an objective without a fixed entry in its sense takes the
worst value over the valid designs plus 10 % of their range (``reference_source = "data"``). Points
that do not dominate the reference point add nothing to the hypervolume.

Host-only (NumPy, pandas, moocore); no JAX, so every bad input is refused before anything
compiles.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

__all__ = ["Objective", "Front", "FrontError", "DEFAULT_OBJECTIVES", "DERIVED",
           "REFERENCE_POINT", "ROBUST_OBJECTIVES", "parse_objective", "parse_objectives",
           "objective_values", "minimisation_form", "precheck", "check_objectives",
           "nondominated", "hypervolume",
           "reference_point", "pareto_front", "front_of_sweep", "check_robust_source",
           "load_robust_table",
           "FRONT_TABLE", "FRONT_META", "write_front", "tradeoff", "tradeoff_words",
           "hypervolume_words",
           "spread_rows", "TRADEOFF_ROLES"]

FRONT_TABLE = "front.parquet"
"""The front's designs, written by :func:`write_front` (read by ``crosscheck --from``)."""
FRONT_META = "front.json"
"""The front's objectives, hypervolume, reference point and the sweep's simulation settings."""

_ROBUST_TABLE, _ROBUST_META = "robust.parquet", "robust.json"  # strider robust --out (robust.py)


class FrontError(ValueError):
    """Bad input to the front (an unknown objective, a bad sense, no valid design, a
    robustness table of another sweep); the message names it."""


@dataclass(frozen=True)
class Objective:
    """One objective of the front.

    Attributes:
        name: a results-table column or a :data:`DERIVED` name.
        sense: ``"min"`` or ``"max"``.
    """

    name: str
    sense: str

    def __post_init__(self) -> None:
        if self.sense not in ("min", "max"):
            raise FrontError(f"objective {self.name!r}: sense {self.sense!r} is invalid; "
                             "allowed: min | max")

    @property
    def sign(self) -> float:
        """+1 for ``min``, -1 for ``max``: the factor to the minimisation form."""
        return 1.0 if self.sense == "min" else -1.0

    def text(self) -> str:
        """``NAME:SENSE``, as on the command line."""
        return f"{self.name}:{self.sense}"


DEFAULT_OBJECTIVES: tuple[Objective, ...] = (
    Objective("stride", "max"),
    Objective("impact_speed", "min"),
    Objective("cg_height_change_abs", "min"),
    Objective("stability_margin", "max"),
)
"""The default front: one objective per Table 1 criterion (module docstring). The stride
is maximised rather than held at the 'ideal' stride because the ideal stride of the cost
(twice the start spacing) is itself set by the design's release pose; the stance
width/height criterion is what the ratio is for, the final tripod's static stability."""

ROBUST_OBJECTIVES: tuple[str, ...] = ("p_valid", "robust_cost")
"""Columns a robustness table (``strider robust --out``) adds to the objectives."""

DERIVED: dict[str, tuple[str, Callable[[pd.DataFrame], np.ndarray]]] = {
    "impact_speed": ("swing-foot speed at touchdown, hypot(impact_vx, impact_vy) [m/s]",
                     lambda f: np.hypot(f["impact_vx"].to_numpy(float),
                                        f["impact_vy"].to_numpy(float))),
    "cg_height_change_abs": ("|cg_height_change| [m]",
                             lambda f: np.abs(f["cg_height_change"].to_numpy(float))),
}
"""Objectives computed from table columns: ``{name: (meaning, frame -> (N,))}``."""

REFERENCE_POINT: dict[str, tuple[str, float]] = {
    "stride": ("max", 0.0),                # no progress
    "impact_speed": ("min", 6.0),          # ~ a foot dropped from the robot's height
    "cg_height_change_abs": ("min", 0.25),  # 25 cm: far beyond any upright (10 deg) landing
    "stability_margin": ("max", 0.0),      # the CG over the edge of the final support
    "p_valid": ("max", 0.0),
    "robust_cost": ("min", 100.0),         # Config.failure_penalty
    "cost": ("min", 100.0),
}
"""The hypervolume's reference point per objective, ``{name: (sense, value)}``: the worst
value that still counts, in the objective's unit, for the objective taken in that sense
(an objective taken in the other sense, e.g. ``stride:min``, has no fixed reference: the
worst of one sense is the best of the other). Fixed, so fronts of different samplers or
optimisers compare."""


def parse_objective(text: str) -> Objective:
    """``"NAME:min"`` or ``"NAME:max"`` as an :class:`Objective`.

    Raises:
        FrontError: no ``:``, an empty name, or a sense other than min/max.
    """
    name, sep, sense = str(text).rpartition(":")
    if not sep or not name:
        raise FrontError(f"--objective {text!r} is invalid; expected NAME:min or NAME:max")
    return Objective(name.strip(), sense.strip())


def parse_objectives(texts: Iterable[str] | None) -> tuple[Objective, ...]:
    """The objectives given (default :data:`DEFAULT_OBJECTIVES`); a name given twice is refused.

    Raises:
        FrontError: see :func:`parse_objective`; a repeated name.
    """
    objectives = tuple(parse_objective(t) for t in texts or ())
    names = [o.name for o in objectives]
    for name in names:
        if names.count(name) > 1:
            raise FrontError(f"objective {name!r} is given twice")
    return objectives or DEFAULT_OBJECTIVES


def _numeric_columns(frame: pd.DataFrame) -> list[str]:
    return [c for c in frame.columns if pd.api.types.is_numeric_dtype(frame[c])
            and not pd.api.types.is_bool_dtype(frame[c])]


def check_objectives(frame: pd.DataFrame, objectives: Sequence[Objective],
                     where: str = "the results table") -> None:
    """Refuse an objective that is neither a numeric column of ``frame`` nor derivable.

    Raises:
        FrontError: naming the objective and the allowed names.
    """
    known = set(_numeric_columns(frame))
    derivable = {n for n, (_, fn) in DERIVED.items()
                 if all(c in frame for c in _derived_inputs(n))}
    for obj in objectives:
        if obj.name not in known and obj.name not in derivable:
            hint = (" (a column of a robustness table: pass --robust DIR2)"
                    if obj.name in ROBUST_OBJECTIVES else "")
            allowed = sorted(derivable) + sorted(c for c in known if c != "design_id")
            raise FrontError(f"objective {obj.name!r} is not a column of {where}{hint}; "
                             f"allowed: {', '.join(allowed)}")


def _derived_inputs(name: str) -> tuple[str, ...]:
    return {"impact_speed": ("impact_vx", "impact_vy"),
            "cg_height_change_abs": ("cg_height_change",)}[name]


def objective_values(frame: pd.DataFrame, objectives: Sequence[Objective]) -> np.ndarray:
    """The objectives of every row in their own unit and sense, (N, M) float64."""
    cols = []
    for obj in objectives:
        if obj.name in frame and obj.name not in DERIVED:
            cols.append(frame[obj.name].to_numpy(float))
        else:
            cols.append(DERIVED[obj.name][1](frame))
    return np.stack(cols, axis=1) if cols else np.empty((len(frame), 0))


def minimisation_form(values: np.ndarray, objectives: Sequence[Objective]) -> np.ndarray:
    """``values`` (N, M) with every ``max`` objective negated (all minimised)."""
    return np.asarray(values, float) * np.array([o.sign for o in objectives])


def nondominated(points: np.ndarray) -> np.ndarray:
    """Which rows of ``points`` (N, M), all minimised, no other row dominates, (N,) bool.

    ``a`` dominates ``b`` when ``a <= b`` everywhere and ``a < b`` somewhere
    (``moocore.is_nondominated``); of equal rows only the first is kept.
    """
    import moocore

    points = np.asarray(points, float)
    if len(points) == 0:
        return np.zeros(0, bool)
    return np.asarray(moocore.is_nondominated(points, keep_weakly=False), bool)


def hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """Lebesgue measure of the region the rows of ``points`` (N, M), all minimised,
    dominate and that dominates ``reference`` (M,) (``moocore.hypervolume``); rows that do
    not strictly dominate the reference add nothing; 0 for none."""
    import moocore

    points = np.asarray(points, float)
    reference = np.asarray(reference, float)
    inside = np.all(points < reference, axis=1) if len(points) else np.zeros(0, bool)
    if not inside.any():
        return 0.0
    return float(moocore.hypervolume(points[inside], ref=reference))


def reference_point(objectives: Sequence[Objective], values: np.ndarray | None = None
                    ) -> tuple[np.ndarray, list[str]]:
    """The hypervolume's reference point in the objectives' own units and senses.

    Args:
        objectives: the M objectives.
        values: (N, M) the valid designs' objectives, for objectives without a
            :data:`REFERENCE_POINT` entry in their sense (worst value plus 10 % of the
            range).

    Returns:
        ``(reference (M,), source per objective: "fixed" | "data")``.
    """
    ref, source = [], []
    for j, obj in enumerate(objectives):
        sense, fixed = REFERENCE_POINT.get(obj.name, (None, 0.0))
        if sense == obj.sense:
            ref.append(fixed)
            source.append("fixed")
            continue
        col = np.asarray(values, float)[:, j] if values is not None and len(values) else None
        if col is None or not np.isfinite(col).any():
            ref.append(0.0)
        else:
            lo, hi = float(np.nanmin(col)), float(np.nanmax(col))
            pad = 0.1 * (hi - lo) or 0.1 * max(abs(hi), 1.0)
            ref.append(hi + pad if obj.sense == "min" else lo - pad)
        source.append("data")
    return np.asarray(ref, float), source


@dataclass(frozen=True)
class Front:
    """A Pareto front of valid designs.

    Attributes:
        objectives: the M objectives.
        designs: the front's rows (every column of the table, the derived objectives and
            ``p_valid`` / ``robust_cost`` where known), best first in the first objective.
        hypervolume: of the front against ``reference`` (minimisation form) [product of
            the objectives' units].
        reference: the reference point, (M,), the objectives' own units and senses.
        reference_source: ``"fixed"`` or ``"data"`` per objective.
        n_rows: rows of the table; ``n_valid``: valid ones the front was taken over.
        axes: the swept parameters of the sweep (for printing).
        valid: every valid row the front was taken over (derived objectives included).
        n_left_out: valid rows left out for a non-finite objective value (inf: a limit
            that is off).
        subset: the rows the front was taken over where not all of the table's (e.g.
            ``"the 60 designs of the robustness table"``), else ``""``.
    """

    objectives: tuple[Objective, ...]
    designs: pd.DataFrame
    hypervolume: float
    reference: np.ndarray
    reference_source: list[str]
    n_rows: int
    n_valid: int
    axes: tuple[str, ...] = field(default=())
    valid: pd.DataFrame | None = field(default=None, repr=False)
    n_left_out: int = 0
    subset: str = ""

    def counts_words(self) -> str:
        """``of 332 valid designs, 1024 rows``, with the valid rows left out for a
        non-finite objective and the subset the front was taken over, where any."""
        left = (f"; {self.n_left_out} more valid with a non-finite objective, left out"
                if self.n_left_out else "")
        among = f", among {self.subset}" if self.subset else ""
        return f"of {self.n_valid} valid designs{left}{among}, {self.n_rows} rows"

    @property
    def n_unstable(self) -> int:
        """Front designs that end with the CG outside the final support
        (``stability_margin <= 0``: the tripod must still catch itself)."""
        if "stability_margin" not in self.designs:
            return 0
        return int((self.designs["stability_margin"] <= 0).sum())

    def to_json(self) -> dict[str, Any]:
        """``{"objectives", "designs", "hypervolume", "reference_point", ...,
        "n_unstable"}``."""
        designs = []
        for _, row in self.designs.iterrows():
            rec: dict[str, Any] = {"design_id": int(row["design_id"])}
            for obj in self.objectives:
                rec[obj.name] = float(row[obj.name])
            rec["valid"] = True  # the front is taken over valid rows only
            for extra in ("p_valid", "robust_cost", "cost"):
                if extra in row and extra not in rec and pd.notna(row[extra]):
                    rec[extra] = float(row[extra])
            for key in WALK_KEYS:  # strider front --walk N
                if key in row:
                    rec[key] = _walk_value(row[key])
            rec["params"] = {a: float(row[a]) for a in self.axes if a in row}
            designs.append(rec)
        return {"objectives": [{"name": o.name, "sense": o.sense} for o in self.objectives],
                "designs": designs, "hypervolume": self.hypervolume,
                "reference_point": [float(r) for r in self.reference],
                "reference_source": list(self.reference_source),
                "n_rows": self.n_rows, "n_valid": self.n_valid, "n_left_out": self.n_left_out,
                "n_unstable": self.n_unstable}


WALK_KEYS: tuple[str, ...] = ("steps_taken", "walk_failure", "walks", "map_max_abs_eigenvalue",
                              "self_correcting", "map_failure")
"""Per-design keys that :func:`with_walks` adds (``crosscheck.walk.WALK_COLUMNS``)."""


def _walk_value(x: Any) -> Any:
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def with_walks(front: Front, steps: int, path: str = "straight", options: Any = None,
               with_map: bool = True) -> Front:
    """The front with each design walked ``steps`` steps along ``path`` in the 3D tripod
    (:func:`strider_jax.crosscheck.walk.walk_designs`): columns ``steps_taken``,
    ``walk_failure``, ``walks`` (all N taken), ``walk_wall_s`` and, for designs whose first
    step settles on a usable triangle, the straight gait's map ``map_max_abs_eigenvalue``,
    ``self_correcting`` (``map_failure`` says why where it is NaN).

    Raises:
        ValueError: bad ``steps`` or ``path`` (before any walk), ``jax_enable_x64`` off.
    """
    from strider_jax.core.gait import path_letters
    from strider_jax.crosscheck.confirm import design_from_frame
    from strider_jax.crosscheck.walk import walk_designs

    path_letters(path, steps)
    if front.designs.empty:
        extra = pd.DataFrame({k: pd.Series(dtype=object) for k in WALK_KEYS})
        return replace(front, designs=pd.concat([front.designs, extra], axis=1))
    designs = design_from_frame(front.designs)
    if designs.batch_shape != (len(front.designs),):
        raise ValueError("the front's table has no design parameter column to walk "
                         f"(batch {designs.batch_shape} for {len(front.designs)} rows)")
    table = walk_designs(designs, steps=steps, path=path, options=options, with_map=with_map)
    table.index = front.designs.index
    kept = front.designs.drop(columns=[c for c in table if c in front.designs])
    return replace(front, designs=pd.concat([kept, table], axis=1))


def _with_derived(frame: pd.DataFrame, objectives: Sequence[Objective]) -> pd.DataFrame:
    extra = {o.name: DERIVED[o.name][1](frame) for o in objectives
             if o.name in DERIVED and o.name not in frame}
    return frame.assign(**extra) if extra else frame


def pareto_front(frame: pd.DataFrame, objectives: Sequence[Objective] = DEFAULT_OBJECTIVES,
                 *, where: str = "the results table", axes: Sequence[str] = ()) -> Front:
    """The non-dominated valid rows of ``frame`` over ``objectives``.

    Args:
        frame: a results table (``valid`` column, or the margins).
        objectives: the objectives (default :data:`DEFAULT_OBJECTIVES`).
        where: the table's name in error messages.
        axes: swept parameter names, kept for printing.

    Raises:
        FrontError: an objective that is not a column, or no valid row (with a finite
            value of every objective).
    """
    from strider_jax.tables.masks import valid_mask

    objectives = tuple(objectives)
    if not objectives:
        raise FrontError("no objective given")
    check_objectives(frame, objectives, where)
    frame = _with_derived(frame.reset_index(drop=True), objectives)
    values = objective_values(frame, objectives)
    valid = valid_mask(frame)
    good = valid & np.all(np.isfinite(values), axis=1)
    if valid.any() and not good.any():
        raise FrontError(f"{where}: none of its {int(valid.sum())} valid designs (of "
                         f"{len(frame)} rows) has a finite value of every objective "
                         f"({', '.join(o.name for o in objectives)}; inf: a limit that is "
                         "off): choose objectives with finite values")
    if not good.any():
        raise FrontError(f"{where} has no valid design (of {len(frame)} rows) with a finite "
                         f"value of every objective ({', '.join(o.name for o in objectives)}); "
                         "sample the valid region first ([sample] method = \"valid\")")
    points = minimisation_form(values[good], objectives)
    keep = nondominated(points)
    ref, source = reference_point(objectives, values[good])
    hv = hypervolume(points[keep], minimisation_form(ref[None, :], objectives)[0])
    rows = frame.loc[good].iloc[np.flatnonzero(keep)]
    first = objectives[0]
    rows = rows.sort_values(first.name, ascending=first.sense == "min", kind="stable")
    return Front(objectives=objectives, designs=rows.reset_index(drop=True), hypervolume=hv,
                 reference=ref, reference_source=source, n_rows=len(frame),
                 n_valid=int(good.sum()), axes=tuple(axes),
                 valid=frame.loc[good].reset_index(drop=True),
                 n_left_out=int(valid.sum() - good.sum()))


TRADEOFF_ROLES: tuple[tuple[str, str, str], ...] = (
    ("longest step", "stride", "max"),
    ("softest landing", "impact_speed", "min"),
    ("steadiest CG", "cg_height_change_abs", "min"),
    ("most stable tripod", "stability_margin", "max"),
    ("most robust", "p_valid", "max"),
)
"""``(role, column, sense)``: the front design named for each role (:func:`tradeoff`)."""


def hypervolume_words(front: Front) -> str:
    """``hypervolume H (reference point r_1, ..., r_M)``, and why where a front of designs
    has none (no design is better than the reference point in every objective)."""
    ref = ", ".join(f"{r:g}" for r in front.reference)
    why = (": no front design is better than the reference point in every objective"
           if front.hypervolume == 0.0 and len(front.designs) else "")
    return f"hypervolume {front.hypervolume:.4g} (reference point {ref}{why})"


def tradeoff(front: Front, also: Sequence[str] = ()) -> list[tuple[str, str, pd.Series]]:
    """The front's best design in each of its objectives, named by its role in
    :data:`TRADEOFF_ROLES` (else ``lowest NAME`` / ``highest NAME``); ``p_valid``: ties by
    the lowest ``robust_cost``. The front's own objectives, and the roles of the columns
    ``also`` (e.g. ``p_valid`` from a robustness table), marked ``of the front``: a
    criterion the front was not taken over may have its best valid design off the front.

    Returns:
        ``[(role, column, row)]``.
    """
    rows = front.designs
    roles = {(column, sense): role for role, column, sense in TRADEOFF_ROLES}
    own = {o.name for o in front.objectives}
    extra = [(column, sense) for role, column, sense in TRADEOFF_ROLES
             if column in also and column not in own]
    out = []
    for column, sense in [(o.name, o.sense) for o in front.objectives] + extra:
        if column not in rows or not rows[column].notna().any():
            continue
        role = roles.get((column, sense), f"{'lowest' if sense == 'min' else 'highest'} "
                                          f"{column}")
        if column not in own:
            role = f"{role} of the front"
        keys, ascending = [column], [sense == "min"]
        if column == "p_valid" and "robust_cost" in rows:
            keys, ascending = [column, "robust_cost"], [sense == "min", True]
        best = rows[rows[column].notna()].sort_values(keys, ascending=ascending,
                                                      kind="stable").iloc[0]
        out.append((role, column, best))
    return out


def tradeoff_words(front: Front, also: Sequence[str] = ()) -> list[str]:
    """One line per role of :func:`tradeoff`: ``longest step: design 759 (stride 1.52,
    impact_speed 3.61, ...)``."""
    names = [o.name for o in front.objectives]
    lines = []
    for role, column, row in tradeoff(front, also):
        shown = list(dict.fromkeys([column, *names]))
        values = ", ".join(f"{n} {float(row[n]):.3g}" for n in shown if n in row)
        lines.append(f"{role}: design {int(row['design_id'])} ({values})")
    return lines


def spread_rows(front: Front, n: int | None) -> pd.DataFrame:
    """At most ``n`` of the front's designs, evenly spread along its first objective
    (both ends included for ``n >= 2``; the first for ``n = 1``); all of them for ``n``
    None."""
    rows = front.designs
    if n is None or len(rows) <= n:
        return rows
    pick = np.unique(np.round(np.linspace(0, len(rows) - 1, max(n, 1))).astype(int))
    return rows.iloc[pick]


def check_robust_source(robust_dir: str | Path, sweep_dir: str | Path) -> Path:
    """The robustness table of ``strider robust --out robust_dir``, checked on its files
    alone (no JAX) to hold a table whose recorded source is the sweep ``sweep_dir``.

    Returns:
        The table's path.

    Raises:
        FrontError: no robustness table in ``robust_dir``, or it names another sweep.
    """
    robust_dir = Path(robust_dir)
    path = robust_dir / _ROBUST_TABLE
    if not path.is_file():
        raise FrontError(f"--robust {str(robust_dir)!r} holds no {_ROBUST_TABLE} (the output "
                         "of strider robust --out)")
    meta_path = robust_dir / _ROBUST_META
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    source = meta.get("source")
    if source is not None and not _same_sweep(Path(source), Path(sweep_dir)):
        raise FrontError(f"--robust {str(robust_dir)!r} is a robustness table of another "
                         f"sweep ({source!r}, not {str(sweep_dir)!r})")
    return path


def load_robust_table(robust_dir: str | Path, sweep_dir: str | Path,
                      sweep: pd.DataFrame) -> pd.DataFrame:
    """``p_valid`` and ``robust_cost`` per ``design_id`` from ``strider robust --out DIR2``,
    checked to belong to the sweep ``sweep_dir`` (whose table is ``sweep``).

    Raises:
        FrontError: no robustness table in ``robust_dir``; it names another sweep as its
            source; or one of its designs is not in the sweep with the same parameters.
    """
    robust_dir = Path(robust_dir)
    table = pd.read_parquet(check_robust_source(robust_dir, sweep_dir))
    by_id = sweep.set_index("design_id")
    missing = ~table["design_id"].isin(by_id.index)
    if missing.any():
        raise FrontError(f"--robust {str(robust_dir)!r} is from another sweep: design "
                         f"{int(table['design_id'][missing].iloc[0])} is not in "
                         f"{str(sweep_dir)!r}")
    params = [c for c in table.columns if c in by_id.columns and c not in ROBUST_OBJECTIVES
              and pd.api.types.is_float_dtype(table[c]) and c.startswith(("l", "c", "k", "m",
                                                                           "shank", "cg_"))]
    for c in params:
        here = by_id.loc[table["design_id"], c].to_numpy(float)
        if not np.allclose(here, table[c].to_numpy(float), rtol=1e-6, atol=1e-9):
            raise FrontError(f"--robust {str(robust_dir)!r} is from another sweep: its {c} "
                             f"values differ from those of {str(sweep_dir)!r}")
    return table[["design_id", *[c for c in ROBUST_OBJECTIVES if c in table]]]


def precheck(sweep_dir: str | Path, objectives: Sequence[Objective],
             robust_dir: str | Path | None = None) -> None:
    """The bad-input checks of ``strider front`` on the files alone (pyarrow, no JAX):
    ``sweep_dir`` is a sweep whose chunks verify, every objective a column (or derivable),
    a valid row exists, and ``robust_dir`` holds a robustness table of the same sweep.

    Raises:
        FrontError: naming the directory, the objective or the table (and saying first
            that the sweep is partial, where it is).
        ValueError: a damaged, foreign or missing chunk file (named), or a damaged
            manifest.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    sweep_dir = Path(sweep_dir)
    if not (sweep_dir / "manifest.json").is_file():
        raise FrontError(f"{str(sweep_dir)!r} is not a sweep results directory (no "
                         "manifest.json)")
    from strider_jax.sweep.results import partial_note, verified_chunks

    files = verified_chunks(sweep_dir)  # damaged, foreign or missing ones named
    columns: dict[str, bool] = {}
    n_valid = n_rows = 0
    for path in files:
        schema = pq.read_schema(path)
        for name in schema.names:
            kind = schema.field(name).type
            if pa.types.is_integer(kind) or pa.types.is_floating(kind):
                columns[name] = True
        meta = json.loads((schema.metadata or {}).get(b"strider", b"{}"))
        columns.update(dict.fromkeys(meta.get("constants", {}), True))
        if "valid" in schema.names:
            valid = pq.read_table(path, columns=["valid"]).column("valid")
            n_valid += int(sum(bool(v) for v in valid.to_pylist()))
            n_rows += len(valid)
    if robust_dir is not None:
        robust_path = check_robust_source(robust_dir, sweep_dir)
        columns.update(dict.fromkeys(pq.read_schema(robust_path).names, True))
    numeric = pd.DataFrame({c: pd.Series(dtype=float if num else bool)
                            for c, num in columns.items()})
    check_objectives(numeric, objectives, f"sweep {str(sweep_dir)!r}")
    if files and not n_valid:
        note = partial_note(sweep_dir)
        raise FrontError((f"{note}. " if note else "") + f"sweep {str(sweep_dir)!r} has no "
                         f"valid design (of {n_rows} rows): the front is taken over valid "
                         "steps; sample the valid region first ([sample] method = \"valid\")")


def _same_sweep(source: Path, sweep_dir: Path) -> bool:
    """``source`` (a robustness table's) is ``sweep_dir``, or a sweep of the same spec hash."""
    if source.resolve() == sweep_dir.resolve():
        return True
    other = _spec_hash(source)
    return other is not None and other == _spec_hash(sweep_dir)


def _spec_hash(directory: Path) -> str | None:
    manifest = directory / "manifest.json"
    try:
        return json.loads(manifest.read_text()).get("spec_hash")
    except (OSError, ValueError):
        return None


def front_of_sweep(sweep_dir: str | Path, objectives: Sequence[Objective] | None = None,
                   robust_dir: str | Path | None = None) -> Front:
    """:func:`pareto_front` of a sweep directory, ``p_valid`` / ``robust_cost`` joined from
    ``robust_dir`` where given (the front is then over the designs it holds, if an objective
    needs them).

    Raises:
        FrontError: see :func:`pareto_front` and :func:`load_robust_table`.
        ValueError: ``sweep_dir`` is not a sweep results directory.
    """
    from strider_jax.sweep.results import load, load_manifest

    objectives = tuple(objectives or DEFAULT_OBJECTIVES)
    manifest = load_manifest(sweep_dir)
    frame = load(sweep_dir)
    where = f"sweep {str(sweep_dir)!r}"
    if robust_dir is not None:
        robust = load_robust_table(robust_dir, sweep_dir, frame)
        frame = frame.drop(columns=[c for c in ROBUST_OBJECTIVES if c in frame
                                    and c in robust]).merge(robust, on="design_id", how="left")
        where = f"sweep {str(sweep_dir)!r} with --robust {str(robust_dir)!r}"
        if any(o.name in ROBUST_OBJECTIVES for o in objectives) and "p_valid" in frame:
            check_objectives(frame, objectives, where)
            held = frame["p_valid"].notna()
            front = pareto_front(frame[held], objectives, where=where,
                                 axes=manifest.get("axes", ()))
            return replace(front, n_rows=len(frame),
                           subset=f"the {int(held.sum())} designs of the robustness table")
    return pareto_front(frame, objectives, where=where, axes=manifest.get("axes", ()))


def write_front(front: Front, out: str | Path, settings: Mapping[str, Any],
                extra: Mapping[str, Any] | None = None) -> Path:
    """Write the front's table (``front.parquet``) and ``front.json`` (``extra`` first,
    e.g. whether the sweep is partial; objectives, hypervolume, reference point, and the
    sweep's simulation ``settings`` under ``config``, which ``strider crosscheck --from``
    simulates with) into ``out``."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FrontError(f"--out {str(out)!r} is a file, not a directory")
    out.mkdir(parents=True, exist_ok=True)
    path = out / FRONT_TABLE
    table = front.designs.copy()
    if "failure" in table:
        table["failure"] = table["failure"].astype(str)
    table.to_parquet(path, index=False)
    meta = {**(extra or {}), **{k: v for k, v in front.to_json().items() if k != "designs"}}
    meta["config"] = dict(settings)
    (out / FRONT_META).write_text(json.dumps(meta, indent=2))
    return path
