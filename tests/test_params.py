"""The parameter space (strider_jax.core.params): every rule once; errors name the field and
range."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from strider_jax import make_design
from strider_jax.core.design import (
    Design,
    default_design,
    design_from_columns,
    design_from_rows,
    design_to_columns,
)
from strider_jax.core.params import (
    CG_LINKS,
    PARAM_NAMES,
    PARAMS,
    Box,
    check_names,
    check_values,
    invalid_rows,
    param,
    parse_names,
    rod_inertia,
)
from strider_jax.core.settings import parse_bounds, split_assignment


def test_table_covers_every_design_field_and_defaults_are_allowed():
    fields = {f.name for f in dataclasses.fields(Design)} - {"inertia_given"}
    assert {p.field for p in PARAMS.values()} == fields
    assert tuple(PARAMS) == PARAM_NAMES
    cols = design_to_columns(default_design())
    for name, p in PARAMS.items():
        assert not p.invalid(cols[name]), name
        if p.default is not None:
            assert float(cols[name]) == p.default, name


def test_validity_thresholds_are_parameters():
    assert PARAMS["min_clearance"].default == 0.02 and PARAMS["min_clearance"].unit == "m"
    assert PARAMS["max_end_lean_deg"].default == 10.0
    make_design(min_clearance=0.0, max_end_lean_deg=90.0)
    with pytest.raises(ValueError, match=r"min_clearance = -0\.01 .*allowed range \[0, inf\) m"):
        make_design(min_clearance=-0.01)
    with pytest.raises(ValueError, match=r"max_end_lean_deg = 0\.0 .*\(0, 90\] deg"):
        make_design(max_end_lean_deg=0.0)
    with pytest.raises(ValueError, match=r"max_end_lean_deg = 91\.0"):
        make_design(max_end_lean_deg=91.0)


@pytest.mark.parametrize(("name", "value", "bad"), [
    ("l3", 0.0, True),            # open lower bound excluded
    ("c3", 0.0, False),           # closed lower bound included
    ("phi0", math.pi, False),     # upper bound included
    ("phi0", 3.2, True),          # above the upper bound
    ("k", math.nan, True),        # NaN never
    ("kp", math.inf, True),       # inf only where allowed
    ("tau_max_rotator", math.inf, False),
    ("tau_max_rotator", -math.inf, True),
])
def test_range_rule(name, value, bad):
    assert bool(param(name).invalid(value)) is bad


def test_range_error_names_field_value_design_and_range():
    with pytest.raises(ValueError, match=r"kd = -1\.0 \(design 1\) is invalid: flexure PD "
                                         r"damping; allowed range \[0, inf\) N m s/rad"):
        check_values({"kd": np.array([1.0, -1.0, -2.0])})


def test_cg_rule_in_every_form():
    assert CG_LINKS[3] == ("c4", "l4")
    with pytest.raises(ValueError, match=r"c4 = 1\.5 m lies outside its link \(design 0\): "
                                         r"the CG must satisfy 0 <= c4 <= l4 = 1\.3 m"):
        check_values({"c4": np.array([1.5]), "l4": np.array([1.3])})
    check_values({"c4": 1.5})  # the rule needs both ends of the link
    base = default_design()
    bad, reasons = invalid_rows({"c4": np.array([0.2, 1.4, -1.0])}, base.get)
    assert bad.tolist() == [False, True, True]
    assert reasons == {"c4 range": 1, "c4 > l4": 1}


def test_name_rules():
    with pytest.raises(ValueError, match="unknown design parameter 'l5'; known parameters: l1"):
        param("l5")
    with pytest.raises(ValueError, match="repeat a name"):
        check_names(("k", "k"))
    with pytest.raises(ValueError, match="no parameters given"):
        parse_names(" , ")
    assert parse_names("l3, k") == ("l3", "k")


def test_assignments_and_bounds():
    assert split_assignment(" l3 = 0.6 ") == ("l3", "0.6")
    with pytest.raises(ValueError, match="--target 'x': expected METRIC=VALUE"):
        split_assignment("x", "--target", "METRIC=VALUE")
    assert parse_bounds(["l3=0.4:0.8"]) == {"l3": (0.4, 0.8)}
    with pytest.raises(ValueError, match="--bounds 'zz=1:2': unknown design parameter 'zz'"):
        parse_bounds(["zz=1:2"])


def test_rod_inertia_is_the_designs_and_tables_round_trip():
    design = design_from_columns({"l3": np.array([0.5, 0.7]), "I4": np.array([0.0, 0.2])}, 2)
    design = design.replace(inertia_given=design.inertia_given.at[0, 3].set(False))
    inertia = np.asarray(design.link_inertias())
    rod = rod_inertia(np.asarray(design.mass), np.asarray(design.length),
                      np.asarray(design.inertia_scale)[:, None])
    np.testing.assert_allclose(inertia[0], rod[0])
    assert inertia[1, 3] == 0.2 and inertia[1, 2] == pytest.approx(rod[1, 2])
    back = design_from_rows(design_to_columns(design))
    np.testing.assert_array_equal(np.asarray(back.inertia_given),
                                  [[False] * 4, [False, False, False, True]])
    np.testing.assert_allclose(np.asarray(back.link_inertias()), inertia)
    # an fp32 table (an f32 sweep's) rounds the inertia and the lengths and masses apart:
    # its rod inertias are still rods
    f32 = {k: np.asarray(v, np.float32) for k, v in design_to_columns(design).items()}
    np.testing.assert_array_equal(np.asarray(design_from_rows(f32).inertia_given),
                                  [[False] * 4, [False, False, False, True]])
    cast = {k: v.astype(np.float64) for k, v in f32.items()}  # as tables/kinematics reads it
    np.testing.assert_array_equal(np.asarray(design_from_rows(cast).inertia_given),
                                  [[False] * 4, [False, False, False, True]])


def test_one_box_for_sampling_and_refinement():
    from strider_jax.refine import Box as RefineBox

    box = Box(("l3", "k"), (0.5, 1.0), (1.5, 10.0), (False, True))
    u = np.array([[0.25, 0.5]])
    np.testing.assert_allclose(box.to_unit(box.from_unit(u)), u)
    assert box.problem()["bounds"][1] == [0.0, math.log(10.0)]
    with pytest.raises(ValueError, match=r"m4: the range \[-1, 1\] leaves the allowed range "
                                         r"\(0, inf\) kg"):
        Box(("m4",), (-1.0,), (1.0,))
    assert Box(("w1",), (0.5,), (2.0,)).size == 1  # a weight may be sampled ...
    with pytest.raises(ValueError, match="cost weight"):
        RefineBox(("w1",), (0.5,), (2.0,))  # ... but is not free in a refinement
    with pytest.raises(ValueError, match="linear"):
        RefineBox(("k",), (1.0,), (2.0,), (True,))


def test_params_module_loads_no_jax():
    path = Path(__file__).parents[1] / "src" / "strider_jax" / "core" / "params.py"
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('params', {str(path)!r})\n"
            "mod = importlib.util.module_from_spec(spec); sys.modules['params'] = mod\n"
            "spec.loader.exec_module(mod)\n"
            "assert 'jax' not in sys.modules, 'params.py imported jax'\n"
            "print(len(mod.PARAMS))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert int(out.stdout) == len(PARAMS)


def test_refine_package_keeps_its_public_names():
    import strider_jax.refine as refine

    names = ("COST_TERMS", "PAPER_BOUNDS", "Box", "Evaluation", "Objective", "Refinement",
             "RefineSettings", "Run", "Stop", "convergence_figure", "convergence_frame",
             "default_bounds", "default_chunk", "gradient_config", "make_box", "minimize",
             "parse_bounds", "parse_names", "refine", "refinement_table", "value_and_gradient")
    assert set(names) <= set(refine.__all__)
    for name in refine.__all__:
        assert getattr(refine, name) is not None, name
    assert refine.PAPER_BOUNDS["c4"] == (0.0, 0.75)
