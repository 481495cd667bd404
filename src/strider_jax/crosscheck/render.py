"""Pictures of the 3D step through MuJoCo's renderer (offscreen OpenGL: EGL or OSMesa).

The step is rolled out in MuJoCo C (:func:`~.tripod.rollout_tripod_c`) and its recorded
``qpos`` replayed into the renderer. MuJoCo picks its OpenGL platform from ``MUJOCO_GL``
when it is first imported; :func:`prefer_headless_gl` sets it to ``egl`` if unset and
mujoco is not imported yet. Without a usable backend :class:`RenderUnavailable` explains
what is missing.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from strider_jax.core.design import Design
from strider_jax.crosscheck.mjcf_tripod import TripodOptions, tripod_model

__all__ = ["RenderUnavailable", "prefer_headless_gl", "render_step", "render_walk", "save_image",
           "save_video"]

CAMERAS: tuple[str, ...] = ("side", "iso", "track")
"""Cameras of the tripod MJCF: fixed side view, fixed 3/4 view, CG-tracking side view."""


class RenderUnavailable(ValueError):
    """No OpenGL backend (or video encoder) is available for rendering."""


def prefer_headless_gl() -> str | None:
    """Set ``MUJOCO_GL=egl`` unless it is set or mujoco is already imported; returns it."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")


def _renderer(model: Any, width: int, height: int) -> Any:
    import mujoco

    try:
        return mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # noqa: BLE001 -- any GL failure means "no backend"
        backend = os.environ.get("MUJOCO_GL", "(unset: GLFW, needs a display)")
        raise RenderUnavailable(
            f"MuJoCo's renderer found no usable OpenGL backend (MUJOCO_GL={backend}): "
            f"{type(err).__name__}: {err}. Offscreen rendering needs EGL (libEGL + a GPU or "
            "Mesa) or OSMesa (libOSMesa); set MUJOCO_GL=egl or MUJOCO_GL=osmesa before "
            "starting, or run on a machine with a display."
        ) from None



def _check_frames(camera: str, width: int, height: int, fps: float) -> None:
    """Refuse a camera not in :data:`CAMERAS`, a frame outside 16..1280 x 16..720 px or a
    frame rate outside (0, 1000] per second, naming the argument and its range."""
    if camera not in CAMERAS:
        raise ValueError(f"camera = {camera!r} is invalid; allowed: {'|'.join(CAMERAS)}")
    if not (16 <= width <= 1280 and 16 <= height <= 720):
        raise ValueError(f"frame size {width}x{height} is invalid; allowed: width in "
                         "[16, 1280], height in [16, 720] px")
    if not 0.0 < fps <= 1000.0:
        raise ValueError(f"fps = {fps!r} is invalid; allowed range (0, 1000]")


def render_step(design: Design, options: TripodOptions | None = None, camera: str = "side",
                width: int = 640, height: int = 480, fps: float = 30.0,
                tail: float = 0.3) -> tuple[list[np.ndarray], np.ndarray]:
    """Render the 3D step of one design at ``fps`` from release to touchdown + ``tail``.

    Args:
        design: a single design.
        options: 3D settings (``t_max`` bounds the clip).
        camera: one of :data:`CAMERAS`.
        width, height: frame size [px], each in [16, 4096] (height at most 720 and width
            at most 1280: the model's offscreen buffer).
        fps: frames per second of simulated time, in (0, 1000].
        tail: seconds rendered after touchdown [s], >= 0.

    Returns:
        ``(frames, times)``: RGB uint8 arrays (height, width, 3) and their times [s].

    Raises:
        ValueError: bad arguments or design; :class:`RenderUnavailable` without OpenGL.
    """
    import mujoco

    from strider_jax.crosscheck.tripod import rollout_tripod_c

    _check_frames(camera, width, height, fps)
    if not tail >= 0.0:
        raise ValueError(f"tail = {tail!r} is invalid; allowed: >= 0 s")
    options = options or TripodOptions()
    roll = rollout_tripod_c(design, options, tail=tail)
    model = tripod_model(design, options)
    data = mujoco.MjData(model)
    renderer = _renderer(model, width, height)
    every = max(1, round(1.0 / (fps * options.dt)))
    picks = np.arange(0, len(roll.t), every)
    frames = []
    try:
        for k in picks:
            data.qpos[:] = roll.qpos[k]
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=camera)
            frames.append(renderer.render().copy())
    finally:
        renderer.close()
    return frames, roll.t[picks]


def render_walk(walk: Any, camera: str = "track", width: int = 640, height: int = 480,
                fps: float = 30.0) -> tuple[list[np.ndarray], np.ndarray]:
    """Render a :class:`~strider_jax.crosscheck.walk.Walk` step after step (step, settle,
    reset), each step's model placed in the world by its frame (the hub's free joint moved
    by the step's origin and heading).

    Returns:
        ``(frames, times)`` as :func:`render_step`, times counted over the whole walk [s].

    Raises:
        ValueError: bad arguments or a walk without steps; :class:`RenderUnavailable`.
    """
    import mujoco

    _check_frames(camera, width, height, fps)
    steps = [s for s in walk.steps if s.model is not None and len(s.qpos)]
    if not steps:
        raise ValueError("the walk has no step to render")
    frames, times, t0 = [], [], 0.0
    for st in steps:
        model, dt = st.model, st.model.opt.timestep
        data = mujoco.MjData(model)
        renderer = _renderer(model, width, height)
        c, s = np.cos(st.heading), np.sin(st.heading)
        yaw = np.array([np.cos(0.5 * st.heading), 0.0, 0.0, np.sin(0.5 * st.heading)])
        every = max(1, round(1.0 / (fps * dt)))
        try:
            for k in range(0, len(st.qpos), every):
                q = st.qpos[k].copy()
                x, y = q[0], q[1]
                q[0], q[1] = st.origin[0] + c * x - s * y, st.origin[1] + s * x + c * y
                quat = np.zeros(4)
                mujoco.mju_mulQuat(quat, yaw, q[3:7])
                q[3:7] = quat
                data.qpos[:] = q
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=camera)
                frames.append(renderer.render().copy())
                times.append(t0 + k * dt)
        finally:
            renderer.close()
        t0 += len(st.qpos) * dt
    return frames, np.array(times)


def save_image(frames: Sequence[np.ndarray], times: np.ndarray, path: str | Path,
               panels: int = 5) -> Path:
    """Save ``panels`` frames spread over the clip side by side as one PNG/JPEG, each
    labelled with its time."""
    from PIL import Image, ImageDraw

    if not frames:
        raise ValueError("no frames to save")
    idx = np.unique(np.linspace(0, len(frames) - 1, min(panels, len(frames))).round().astype(int))
    h, w = frames[0].shape[:2]
    strip = Image.new("RGB", (w * len(idx), h), "white")
    for j, i in enumerate(idx):
        tile = Image.fromarray(frames[i])
        ImageDraw.Draw(tile).text((8, 8), f"t = {times[i]:.2f} s", fill=(0, 0, 0))
        strip.paste(tile, (j * w, 0))
    path = Path(path)
    strip.save(path)
    return path


def save_video(frames: Sequence[np.ndarray], path: str | Path, fps: float = 30.0) -> Path:
    """Save the frames as ``.mp4`` (ffmpeg on PATH, H.264) or ``.gif`` (Pillow).

    Raises:
        RenderUnavailable: ``.mp4`` without ffmpeg (the message suggests ``.gif``).
        ValueError: another extension, or no frames.
    """
    if not frames:
        raise ValueError("no frames to save")
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:],
                       duration=max(1, round(1000.0 / fps)), loop=0)
        return path
    if suffix != ".mp4":
        raise ValueError(f"video {str(path)!r}: allowed extensions .mp4 (ffmpeg) or .gif")
    ffmpeg = shutil.which("ffmpeg")
    if ffmpeg is None:
        raise RenderUnavailable("writing .mp4 needs ffmpeg on PATH (not found); "
                                "use --out FILE.gif, or FILE.png for a still strip")
    h, w = frames[0].shape[:2]
    cmd = [ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24",
           "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-an", "-vcodec", "libx264",
           "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", str(path)]
    proc = subprocess.run(cmd, input=b"".join(np.ascontiguousarray(f).tobytes()
                                              for f in frames), capture_output=True)
    if proc.returncode != 0:
        raise RenderUnavailable(f"ffmpeg failed: {proc.stderr.decode(errors='replace')}")
    return path
