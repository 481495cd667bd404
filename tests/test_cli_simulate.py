"""``strider simulate``: JSON keys, both engines, figures."""

from __future__ import annotations

import json

import pytest

from strider_jax.cli import main

KEYS = {"step_time", "stride", "step_speed", "max_clearance", "impact_vx", "impact_vy",
        "cg_height_change", "start_lean_deg", "start_spacing", "initial_penetration", "cost",
        "failure"}


def _json(argv, capsys):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_simulate_json_both_engines_agree(capsys):
    ours = _json(["simulate", "--json", "--set", "c4=0.3", "--set", "contact=lenient"], capsys)
    ref = _json(["simulate", "--json", "--engine", "reference", "--set", "c4=0.3",
                 "--set", "contact=lenient"], capsys)
    assert set(ours) >= KEYS and set(ref) >= KEYS
    assert ours["failure"] == ref["failure"] == "ok"
    for key in KEYS - {"failure"}:
        assert ours[key] == pytest.approx(ref[key], rel=1e-4, abs=1e-6), key
    # ok but not valid: the verdict names each margin that is not > 0, in both engines
    assert ours["valid"] is ref["valid"] is False
    assert ours["verdict"] == ref["verdict"] and ours["verdict"].startswith(
        "not a valid step: margin_")
    assert ours["contact"] == ref["contact"] == "lenient"
    assert ours["time_loop"] == "xla"  # auto: one design runs on the XLA engine


def test_simulate_design_file_and_figures(tmp_path, capsys):
    design = tmp_path / "d.toml"
    design.write_text('l3 = 0.6\ncontact = "lenient"\n')
    png, gif = tmp_path / "step.png", tmp_path / "step.gif"
    out = _json(["simulate", "--json", "--design", str(design), "--set", "k=6",
                 "--plot", str(png), "--animate", str(gif)], capsys)
    assert out["failure"] in {"ok", "landed_behind", "no_touchdown", "fell"}
    assert png.stat().st_size > 10_000
    assert gif.read_bytes()[:3] == b"GIF"


def test_simulate_liftoff_json_and_contact_figure(tmp_path, capsys):
    """``--set contact=liftoff``: the lift-off keys, the reference's same outcome, and the
    ground-force figure beside the step figure."""
    png = tmp_path / "step.png"
    ours = _json(["simulate", "--json", "--set", "contact=liftoff", "--set", "mu=0",
                  "--plot", str(png)], capsys)
    ref = _json(["simulate", "--json", "--engine", "reference", "--set", "contact=liftoff",
                 "--set", "mu=0"], capsys)
    assert ours["failure"] == ref["failure"] == "ok"
    for key in ("liftoff_time", "slide_distance", "step_time", "stride"):
        assert ours[key] > 0.0, key
        assert ours[key] == pytest.approx(ref[key], rel=1e-4, abs=1e-6), key
    assert png.stat().st_size > 10_000
    assert (tmp_path / "step_contact.png").stat().st_size > 10_000


def test_a_setting_given_as_a_flag_is_named_by_the_flag(tmp_path, capsys):
    """A library refusal ``cvar_alpha = 0.0 is invalid`` of a value the user typed as
    ``--cvar 0`` names ``--cvar`` (the newcomer review of 2026-12-25); the rest as it was."""
    from strider_jax.cli import build_parser, main, named_by_flag

    parser = build_parser()
    robust = parser.parse_args(["robust", "d", "--cvar", "0", "--out", "o"])
    assert named_by_flag("cvar_alpha = 0.0 is invalid; allowed range (0, 1]", parser,
                         robust) == "--cvar = 0.0 is invalid; allowed range (0, 1]"
    walk = parser.parse_args(["walk", "--steps", "0"])
    assert named_by_flag("steps = 0 is invalid", parser, walk) == "--steps = 0 is invalid"
    assert named_by_flag("steps = 5 is invalid", parser, walk) == "steps = 5 is invalid"
    assert named_by_flag("sweep 'x' has no column", parser, walk) == "sweep 'x' has no column"
    assert named_by_flag("nope = 1 is invalid", parser, walk) == "nope = 1 is invalid"
    assert main(["robust", str(tmp_path), "--top", "2", "--samples", "0",
                 "--out", str(tmp_path / "r")]) == 2
    assert "error: --samples = 0 is invalid" in capsys.readouterr().err
