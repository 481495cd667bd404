"""The signed step margins and ``valid`` (docs/model.md, *Valid step*), fp64.

- Each margin changes sign exactly where the failure code (or validity) changes: one
  parameter is bisected across each boundary around a valid lift-off step (Table 2 with a
  trailing shank, ``shank_angle0_deg = -14``), and the reference gives the same codes and
  margins at both ends of the final bracket.
- ``valid == all(margin > 0)`` over a batch that holds every failure code, the margin that
  covers each failure is negative, and every margin is finite.
- Gradients of the margins match central differences, also where no release pose exists.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest

from finite_differences import assert_grad_matches_central_differences
from strider_jax import Config, Failure, design_from_columns, make_design, simulate
from strider_jax.core.names import MARGIN_NAMES, METRIC_NAMES
from strider_jax.physics.metrics import _COVERS, FAILED_MARGIN
from strider_jax.physics.simulate import simulate_step
from strider_jax.physics.start import release_margin
from strider_jax.reference import MARGIN_KEYS, simulate_reference
from strider_jax.tables.frames import rank_order, results_frame, valid_mask

BASE = {"shank_angle0_deg": -14.0}  # a valid lift-off step (docs/liftoff.md, section 3)
LIFTOFF = Config(contact="liftoff", t_max=1.0, precision="f64")
LENIENT = Config(contact="lenient", t_max=1.0, precision="f64")
POINTS, ROUNDS = 8, 3

# name: (parameter, low, high, margin, continuous); the bracket holds one change of
# (failure, valid) around BASE, found by a scan (the docstring of each is its boundary)
BOUNDARIES = {
    "release": ("l4", 1.2067, 1.2333, "margin_release", True),  # infeasible_start | step
    "ahead": ("k", 4.0, 4.5, "margin_ahead", True),  # landed_behind | ok
    "upright": ("k", 6.0, 6.5, "margin_upright", True),  # valid | ok, lands leaning
    "time": ("l4", 1.4733, 1.5, "margin_time", True),  # ok | no_touchdown at t_max
    "floor": ("phi0", 0.0333, 0.08, "margin_floor", False),  # ok | immediate_contact
    "fall": ("cg_offset", 0.4, 0.4667, "margin_fall", True),  # ok | fell
    "clearance": ("min_clearance", 0.05, 0.1, "margin_clearance", True),  # valid | ok
}


def _state(result, i: int) -> tuple[int, bool]:
    return int(result.failure[i]), bool(result.valid[i])


def _run(points: dict[str, np.ndarray]):
    """One batch: every boundary's points, (len(BOUNDARIES) * POINTS,)."""
    base = make_design(BASE)
    cols = {name: np.full(len(BOUNDARIES) * POINTS, float(base.get(name)))
            for name in {b[0] for b in BOUNDARIES.values()}}
    for k, (name, (param, *_)) in enumerate(BOUNDARIES.items()):
        cols[param][k * POINTS:(k + 1) * POINTS] = points[name]
    return simulate(design_from_columns(cols, len(BOUNDARIES) * POINTS, base=base),
                    LIFTOFF).result


@pytest.fixture(scope="module")
def brackets():
    """Bisect every boundary at once: ROUNDS batches, the bracket shrinks 7x per round.

    Returns ``{name: (lo, hi, result_lo, result_hi, first_result)}`` with the results as
    ``{field: float}`` at the bracket's ends.
    """
    bounds = {name: (b[1], b[2]) for name, b in BOUNDARIES.items()}
    first = {}
    ends = {}
    for r in range(ROUNDS):
        points = {name: np.linspace(lo, hi, POINTS) for name, (lo, hi) in bounds.items()}
        result = _run(points)
        for k, name in enumerate(BOUNDARIES):
            rows = range(k * POINTS, (k + 1) * POINTS)
            states = [_state(result, i) for i in rows]
            assert states[0] != states[-1], (name, r, states)  # the bracket holds a change
            j = next(j for j in range(POINTS) if states[j] != states[0])
            row = {i: {f: float(getattr(result, f)[i]) for f in (*METRIC_NAMES, "failure",
                                                                 "valid")} for i in rows}
            if r == 0:
                first[name] = (row[rows[0]], row[rows[-1]])
            bounds[name] = (points[name][j - 1], points[name][j])
            ends[name] = (row[rows[j - 1]], row[rows[j]])
    return {name: (*bounds[name], *ends[name], first[name]) for name in BOUNDARIES}


@pytest.mark.parametrize("name", list(BOUNDARIES))
def test_margin_changes_sign_where_the_outcome_changes(brackets, name):
    _, _, _, margin, continuous = BOUNDARIES[name]
    lo, hi, at_lo, at_hi, (first_lo, first_hi) = brackets[name]
    assert (at_lo["failure"], at_lo["valid"]) != (at_hi["failure"], at_hi["valid"])
    for row in (at_lo, at_hi):
        assert bool(row["valid"]) == all(row[m] > 0.0 for m in MARGIN_NAMES)
        if row["valid"]:
            assert row["failure"] == int(Failure.OK)
    # the covering margin flips sign across the bracket
    assert at_lo[margin] * at_hi[margin] < 0.0, (at_lo[margin], at_hi[margin])
    if name not in ("release", "floor"):  # there the whole step appears or changes
        for m in MARGIN_NAMES:
            if m != margin:
                assert at_lo[m] * at_hi[m] > 0.0, (m, at_lo[m], at_hi[m])
    if continuous:  # the margin goes to zero from both sides (7^3 = 343x shorter bracket)
        scale = max(abs(first_lo[margin]), abs(first_hi[margin]))
        # (linear in the parameter: 1/343 = 0.003 of the first bracket's; measured
        # 0.0007-0.0046; a jump of a percent of the margin's scale would fail)
        assert max(abs(at_lo[margin]), abs(at_hi[margin])) <= 0.01 * scale
    assert hi - lo <= (BOUNDARIES[name][2] - BOUNDARIES[name][1]) / 7**ROUNDS * 1.0001


@pytest.mark.slow
@pytest.mark.parametrize("name", list(BOUNDARIES))
def test_reference_agrees_at_each_boundary(brackets, name):
    """The independent reference at both ends of the final bracket: same failure code,
    same validity, margins within 2e-6 (m, s) and 2e-5 deg; margin_release within 1e-5 m:
    without a pose the JAX model holds the pelvis at a = 1 - 1e-6 (a finite arccos slope),
    the reference at a = 1, which moves the solved lean by O(sqrt(1e-6))."""
    param, *_ = BOUNDARIES[name]
    lo, hi, at_lo, at_hi, _ = brackets[name]
    for value, row in ((lo, at_lo), (hi, at_hi)):
        ref = simulate_reference({**BASE, param: float(value), "contact": "liftoff",
                                  "t_max": LIFTOFF.t_max})
        assert ref.failure == Failure(int(row["failure"])).label, (value, ref.failure)
        assert ref.valid == bool(row["valid"])
        for m in MARGIN_KEYS:
            tol = {"margin_upright": 2e-5, "margin_release": 1e-5}.get(m, 2e-6)
            if row["failure"] == int(Failure.INFEASIBLE_START):
                tol = 1e-5  # every margin is margin_release
            if row["failure"] == int(Failure.FELL):
                # the JAX step ends at the end of the RK4 step in which the hip passed the
                # ground (not interpolated), the reference at the event: up to dt apart
                tol = {"margin_upright": 0.5, "margin_time": 1.1e-3}.get(m, 5e-3)
            # falling with the stance near horizontal, the swing is fast: RK4 at dt = 1 ms
            # keeps 1e-3 of the reference there
            rel = 1e-3 if name == "fall" else 0.0
            assert ref.metrics[m] == pytest.approx(row[m], rel=rel, abs=tol), (value, m)


# one design per failure code (liftoff unless noted); mu and t_max as LIFTOFF
CODES = {
    "ok, valid": {},
    "ok, leaning": {"k": 7.0},
    "infeasible_start": {"l3": 0.3},
    "immediate_contact": {"phi0": 0.1},
    "no_touchdown": {"l4": 1.5},
    "fell": {"cg_offset": 0.6},
    "landed_behind": {"k": 2.0},
    "diverged": {"k": 1e9},
    "no_liftoff": {"shank_angle0_deg": 10.0},
}


def test_valid_is_all_margins_positive_over_every_failure_code():
    names = sorted({p for over in CODES.values() for p in over})
    base = make_design(BASE)
    pad = len(BOUNDARIES) * POINTS - len(CODES)  # the bisection's batch shape: one compile
    cols = {n: np.array([over.get(n, float(base.get(n))) for over in CODES.values()]
                        + [float(base.get(n))] * pad) for n in names}
    batch = design_from_columns(cols, len(CODES) + pad, base=base)
    result = jax.tree.map(lambda v: v[:len(CODES)], simulate(batch, LIFTOFF).result)
    failure = np.asarray(result.failure)
    assert set(failure) == {int(f) for f in Failure}  # every code is here
    margins = np.stack([np.asarray(getattr(result, m)) for m in MARGIN_NAMES])
    assert np.all(np.isfinite(margins))
    valid = np.asarray(result.valid)
    np.testing.assert_array_equal(valid, np.all(margins > 0.0, axis=0))
    np.testing.assert_array_equal(valid, [True] + [False] * (len(CODES) - 1))
    assert failure[1] == int(Failure.OK) and float(result.margin_upright[1]) < 0.0
    for m, codes in _COVERS.items():
        for code in codes:
            assert np.all(np.asarray(getattr(result, m))[failure == int(code)]
                          <= -FAILED_MARGIN), (m, code)
    # no release pose: every margin is the release margin (negative)
    row = list(CODES).index("infeasible_start")
    assert np.all(margins[:, row] == margins[0, row]) and margins[0, row] < 0.0
    # the results table carries the same validity, and ranks the valid step first
    frame = results_frame(jax.tree.map(lambda v: v[:len(CODES)], batch), result)
    np.testing.assert_array_equal(frame["valid"].to_numpy(), valid)
    np.testing.assert_array_equal(valid_mask(frame.drop(columns="valid")), valid)


def test_lenient_and_strict_floor_margins():
    """Table 2: the lenient step is ok but invalid (its dip), strict calls the same dip
    immediate_contact; both floor margins are the dip below -penetration_tol."""
    design = make_design()
    lenient = simulate(design, LENIENT).result
    strict = simulate(design, LENIENT.replace(contact="strict")).result
    assert int(lenient.failure) == int(Failure.OK) and not bool(lenient.valid)
    dip = float(lenient.initial_penetration)
    assert float(lenient.margin_floor) == pytest.approx(LENIENT.resolved_penetration_tol - dip,
                                                         rel=1e-12)
    assert int(strict.failure) == int(Failure.IMMEDIATE_CONTACT)
    assert float(strict.margin_floor) < -LENIENT.resolved_penetration_tol
    ref = simulate_reference({"contact": "lenient", "t_max": 1.0})
    assert ref.metrics["margin_floor"] == pytest.approx(float(lenient.margin_floor), abs=1e-6)


def test_rank_order_puts_valid_designs_first():
    frame = pd.DataFrame({"design_id": [0, 1, 2, 3, 4], "cost": [0.1, 5.0, 0.2, np.nan, 1.0],
                          "valid": [False, True, False, True, True],
                          "failure": ["ok", "ok", "ok", "ok", "fell"]})
    assert list(rank_order(frame)) == [1, 0, 2]  # valid, then cost; NaN and failed never
    assert list(rank_order(frame, ok_only=False)) == [4, 1, 0, 2]


GRAD_NAMES = ("l3", "l4", "c4", "k", "shank_angle0_deg", "cg_offset")


def _margins_of(x: jax.Array, design) -> jax.Array:
    for name, value in zip(GRAD_NAMES, x, strict=True):
        design = design.set(name, value)
    result = simulate_step(design, LENIENT).result
    return jnp.stack([getattr(result, m) for m in MARGIN_NAMES])


def test_margin_gradients_match_central_differences():
    """Forward-mode Jacobian of the seven margins (lenient) against central differences,
    at a step and where no release pose exists (there: finite, through double-where)."""
    singles = [make_design(BASE), make_design(l3=0.3)]
    design = jax.tree.map(lambda *v: jnp.stack(v), *singles)
    x = jnp.array([[float(d.get(n)) for n in GRAD_NAMES] for d in singles])
    jac = np.asarray(jax.jit(jax.vmap(jax.jacfwd(_margins_of)))(x, design))  # (2, 7, 6)
    assert np.all(np.isfinite(jac))
    h = 1e-6 * np.maximum(1.0, np.abs(np.asarray(x)))  # (2, 6)
    steps = np.stack([np.diag(h[i]) for i in range(2)])  # (2, 6, 6)
    xs = np.concatenate([np.asarray(x)[:, None] + steps, np.asarray(x)[:, None] - steps], 1)
    big = jax.tree.map(lambda v: jnp.repeat(v, 12, axis=0), design)
    values = np.asarray(jax.jit(jax.vmap(_margins_of))(jnp.asarray(xs.reshape(24, 6)), big))
    values = values.reshape(2, 2, 6, len(MARGIN_NAMES))
    fd = (values[:, 0] - values[:, 1]) / (2 * h[..., None])  # (2, 6, 7)
    np.testing.assert_allclose(jac, np.swapaxes(fd, 1, 2), rtol=1e-4, atol=1e-6)
    assert np.any(np.abs(jac[0]) > 1e-3)  # the step's margins do move


def _release(x: jax.Array) -> jax.Array:
    return release_margin(make_design(BASE).set("l3", x[0]).set("cg_offset", x[1]))


def test_release_margin_gradient():
    """jax.grad of margin_release in (l3, cg_offset) with and without a release pose."""
    for l3 in (0.5, 0.3):
        assert_grad_matches_central_differences(_release, jnp.array([l3, 0.01]),
                                                ("l3", "cg_offset"))
