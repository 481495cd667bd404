"""``strider crosscheck`` and ``strider view3d`` (issue 6, parts 3 and 4)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from strider_jax.cli import main
from strider_jax.crosscheck import render

pytest.importorskip("mujoco")


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_crosscheck_planar_json(capsys):
    js = _json(capsys, ["crosscheck", "--engines", "c", "--n", "4", "--set", "contact=lenient",
                        "--json"])
    assert js["model"] == "planar" and js["n"] == 4 and len(js["designs"]) == 4
    for row in js["designs"]:
        assert "max_angle_error_rad" in row and "touchdown_time_error_s" in row
    assert js["total"]["max_angle_error_rad"] <= 1e-9
    assert js["total"]["touchdown_time_error_s"] <= 1e-9
    assert js["device"]["platform"] in ("cpu", "gpu")


def test_crosscheck_3d_json_and_plot(capsys, tmp_path):
    plot = tmp_path / "x.png"
    js = _json(capsys, ["crosscheck", "--model", "3d", "--t-max-3d", "1.0",
                        "--no-swing-contact", "--json", "--plot", str(plot)])
    # a swing foot through the floor beside the planar model whose foot falls freely
    assert js["planar_contact"] == "lenient"
    row = js["designs"][0]
    for key in ("stepped", "step_time", "stride", "stance_slip", "swing_foot_ground_time"):
        assert key in row
        assert key in js["total"] or key == "stepped"
    assert row["stepped"] is True and js["total"]["stepped"] == 1
    assert row["planar"]["failure"] == "ok"
    assert abs(row["planar"]["step_time"] - row["step_time"]) < 0.01  # not lift-off's 1.53 s
    assert plot.stat().st_size > 10_000


def test_crosscheck_bad_input_is_a_clear_error(capsys):
    assert main(["crosscheck", "--set", "m4=-1"]) == 2
    assert "m4" in capsys.readouterr().err
    assert main(["crosscheck", "--engines", "c,warp"]) == 2
    assert "engines" in capsys.readouterr().err
    # --top and --rel-tol judge the designs of --from; alone they were ignored silently
    assert main(["crosscheck", "--model", "planar", "--rel-tol", "-1"]) == 2
    assert "--rel-tol needs --from DIR" in capsys.readouterr().err
    assert main(["crosscheck", "--top", "3", "--rel-tol", "0.1"]) == 2
    assert "--top and --rel-tol need --from DIR" in capsys.readouterr().err
    # the other model's flags were accepted and did nothing (--dt-3d 99 passed on planar)
    assert main(["crosscheck", "--model", "planar", "--dt-3d", "99", "--friction", "9"]) == 2
    assert "--dt-3d, --friction are for --model 3d, not --model planar" in (
        capsys.readouterr().err)
    assert main(["crosscheck", "--model", "3d", "--dt-study"]) == 2
    assert "--dt-study is for --model planar" in capsys.readouterr().err
    # the 3D settings' errors name their flag (they said dt =, the planar --set name)
    assert main(["crosscheck", "--model", "3d", "--dt-3d", "0.1"]) == 2
    assert "--dt-3d = 0.1 is invalid" in capsys.readouterr().err


def test_video_without_ffmpeg_is_a_clear_error(monkeypatch, tmp_path):
    frames = [np.full((16, 16, 3), i, np.uint8) for i in (0, 128, 255)]
    monkeypatch.setattr(render.shutil, "which", lambda name: None)
    with pytest.raises(render.RenderUnavailable, match="ffmpeg"):
        render.save_video(frames, tmp_path / "a.mp4")
    gif = render.save_video(frames, tmp_path / "a.gif")
    assert gif.stat().st_size > 0


def test_view3d_renders_or_explains(tmp_path):
    out = tmp_path / "step.png"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from strider_jax.cli import main; sys.exit(main())",
         "view3d", "--out", str(out), "--width", "160", "--height", "120", "--fps", "10",
         "--t-max-3d", "0.3", "--panels", "3"],
        capture_output=True, text=True, env=env, timeout=300)
    if proc.returncode == 0:
        from PIL import Image

        img = np.asarray(Image.open(out))
        assert img.shape == (120, 480, 3) and img.std() > 5.0
    else:
        assert proc.returncode == 2 and "OpenGL backend" in proc.stderr


def test_the_rel_tol_help_names_the_library_default(capsys):
    """The parser keeps JAX unloaded, so ``--rel-tol``'s help writes the default as a
    literal: it must be the library's ``REL_TOL``."""
    from strider_jax.crosscheck.confirm import REL_TOL

    with pytest.raises(SystemExit):
        main(["crosscheck", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert f"(default {REL_TOL:g}, crosscheck.confirm.REL_TOL)" in help_text
