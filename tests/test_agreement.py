"""fp64 agreement of the JAX model with the independent scalar reference.

The reference (``strider_jax.reference``: sympy Lagrangian in relative coordinates, SciPy
DOP853 at rtol = atol = 1e-10) shares no code with the JAX model; this file checks that, and
that both give the same failure code and metrics within 1e-4 relative (or 1e-6 absolute)
for the two issue designs and 40 random designs (at least 20 of them step).
"""

from __future__ import annotations

import ast
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from strider_jax import METRIC_NAMES, Config, Failure, design_from_columns, simulate
from strider_jax.core.design import design_to_columns
from strider_jax.reference import resolve_params, simulate_reference

REL, ABS = 1e-4, 1e-6
N_RANDOM = 40
BOX = {"l3": (0.5, 1.5), "l4": (1.2, 1.5), "c4": (0.05, 0.75), "k": (1.0, 10.0)}


# the paper's design with what the random set keeps fixed changed: the knee damping, the PD
# gains, the masses, CGs and lengths of the other links, gravity, a rotator torque limit
# that saturates (a flexure limit that saturates is off by 1.7e-4 at 1 ms: RK4 across the
# kink, 4e-6 at 0.25 ms), so that a sign or a lever arm of any of them shows
CHANGED = ({"b_knee": 0.2}, {"kp": 150.0, "kd": 3.0}, {"m1": 2.5, "m3": 0.9},
           {"m2": 4.0, "m4": 1.5}, {"c1": 0.8, "c2": 0.12, "c3": 0.2}, {"l1": 1.8, "l2": 0.2},
           {"g": 9.0}, {"tau_max_rotator": 1.5})


def _designs() -> dict[str, np.ndarray]:
    from strider_jax.core.params import PARAMS

    rng = np.random.default_rng(20261212)
    cols = {name: rng.uniform(lo, hi, N_RANDOM) for name, (lo, hi) in BOX.items()}
    fixed = {"l3": [0.5, 0.5], "l4": [1.3, 1.3], "c4": [0.42, 0.42], "k": [5.0, 5.0]}
    out = {name: np.concatenate([fixed[name], cols[name]]) for name in BOX}
    out["inertia_scale"] = np.concatenate([[1.0, 3.689], np.ones(N_RANDOM)])
    out["shank_angle0_deg"] = np.concatenate([[0.0, -4.0], np.zeros(N_RANDOM)])
    n = len(out["l3"])
    for name in sorted({k for change in CHANGED for k in change} | set(out)):
        column = out.get(name, np.full(n, PARAMS[name].default))
        out[name] = np.concatenate([column, [c.get(name, PARAMS[name].default)
                                             for c in CHANGED]])
    return out


@pytest.fixture(scope="module")
def pair():
    cols = _designs()
    n = len(cols["l3"])
    design = design_from_columns(cols, n)
    result = simulate(design, Config(contact="lenient")).result
    params = design_to_columns(design)
    refs = []
    for i in range(n):
        p = {name: float(params[name][i]) for name in params if not name.startswith("I")}
        refs.append(simulate_reference(p))
    return result, refs


def test_same_failure_codes(pair):
    result, refs = pair
    jax_labels = [Failure(int(f)).label for f in result.failure]
    assert jax_labels == [r.failure for r in refs]
    assert jax_labels.count("ok") >= 22  # both issue designs and >= 20 random ones
    assert jax_labels[-len(CHANGED):] == ["ok"] * len(CHANGED)


def test_metrics_agree(pair):
    result, refs = pair
    worst = {}
    for i, ref in enumerate(refs):
        if ref.failure != "ok":
            continue
        for name in METRIC_NAMES:
            a, b = float(getattr(result, name)[i]), ref.metrics[name]
            assert math.isfinite(b), name
            err = abs(a - b)
            assert err <= REL * abs(b) or err <= ABS, (i, name, a, b)
            worst[name] = max(worst.get(name, 0.0), err / max(abs(b), ABS / REL))
    assert worst


def test_reference_imports_nothing_from_the_jax_model():
    """Static check: the reference modules import only stdlib, numpy, scipy, sympy and
    ``strider_jax.reference`` itself."""
    allowed = {"numpy", "scipy", "sympy", *sys.stdlib_module_names}
    root = Path(__file__).resolve().parents[1] / "src" / "strider_jax" / "reference"
    for path in root.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{path.name}: relative import"
                names = [node.module or ""]
            for name in names:
                top = name.split(".")[0]
                assert name.startswith("strider_jax.reference") or top in allowed, (
                    f"{path.name} imports {name}")


@pytest.mark.parametrize(("name", "value"), [
    ("kp", -1.0), ("kp", 0.0), ("kd", -0.1), ("phi0", 4.0), ("phi0", -math.pi),
    ("shank_angle0_deg", 90.0), ("shank_angle0_deg", 90.5), ("mu", -0.1), ("mu", 0.0),
    ("max_end_lean_deg", 0.0), ("max_end_lean_deg", 90.0), ("c4", 1.3), ("c4", 1.31),
    ("b_knee", 0.0), ("g", 0.0), ("w2", -1.0), ("tau_max_flexure", 0.0)])
def test_both_models_take_and_refuse_the_same_values(name: str, value: float) -> None:
    """The parameter ranges are the model's, typed in both (the reference took kp = -1 and
    phi0 = 4 and refused a shank angle of 90 deg)."""
    from strider_jax import make_design
    from strider_jax.core.design import validate_design

    def refused(check) -> bool:
        try:
            check()
        except ValueError:
            return True
        return False

    jax_refuses = refused(lambda: validate_design(make_design(**{name: value})))
    assert refused(lambda: resolve_params({name: value})) == jax_refuses, jax_refuses
