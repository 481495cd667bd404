"""``strider walk``: several steps and turns of the 3D tripod, and the step-to-step map.

One design (``--set``/``--design``): the walk's per-step table and summary (``--json``),
``--out DIR`` writes ``walk.json``, ``steps.csv``, ``trace.csv`` and ``path.png``; ``--map``
adds the straight gait's step-to-step map (fixed point, eigenvalues). ``--from DIR``: the
best designs of a refine, robust or sweep directory, each walked, written as
``DIR_OUT/walk.parquet`` with ``steps_taken``, ``walk_failure`` (and with ``--map``
``map_max_abs_eigenvalue``, ``self_correcting``) per design.
"""

from __future__ import annotations

import argparse
from typing import Any

from strider_jax.cli._common import (
    add_design_arguments,
    add_output,
    enable_x64,
    print_json,
    settings_from_args,
    tripod_options,
)

__all__ = ["add_parser", "run"]

_FILES = ("walk.json", "steps.csv", "trace.csv", "path.png", "walk.parquet")
"""What ``--out`` receives (one design: the first four; ``--from``: ``walk.parquet``)."""


TOP = 20
"""Default ``--top``: the best designs of ``--from`` to walk."""


def add_parser(subparsers: Any) -> None:
    """Register the ``walk`` subcommand."""
    parser = subparsers.add_parser(
        "walk", help="walk the 3D tripod several steps along a path",
        description=("Steps released as today, each followed by a settle and a PD posture "
                     "reset with the feet held by friction; the next swing leg is chosen by "
                     "the path (docs/model.md, 'Walking')."),
    )
    add_design_arguments(parser)
    parser.add_argument("--steps", type=int, default=10, metavar="N", help="steps (>= 1)")
    parser.add_argument("--path", default="straight", metavar="PATH",
                        help="straight | left | right | L/R letters for steps 2..N "
                        "(L: swing the right rear leg, turning left)")
    parser.add_argument("--dt-3d", type=float, default=5e-4, metavar="S")
    parser.add_argument("--t-max-3d", type=float, default=2.0, metavar="S",
                        help="longest swing of one step [s]")
    parser.add_argument("--friction", type=float, default=1.0, metavar="MU")
    parser.add_argument("--settle", type=float, default=8.0, metavar="S",
                        help="longest settle after touchdown [s]")
    parser.add_argument("--reset-time", type=float, default=3.0, metavar="S")
    parser.add_argument("--legs", choices=("jointed", "identical", "rod"), default="jointed",
                        help="jointed: every leg has the same hinges, abductors in the hub's "
                        "plane (stance legs Table 2's l1); identical: also the swing leg's "
                        "l3, l4 on the stance legs (l1 from the legs); rod: the cross-check's "
                        "model (docs/model.md, Walking)")
    parser.add_argument("--slip-tol", type=float, default=0.01, metavar="M")
    parser.add_argument("--reset", choices=("simulated", "ideal"), default="simulated",
                        help="simulated: the posture reset and change of roles run in the "
                        "landed model; ideal: none, the next step starts on the settled feet "
                        "(docs/model.md, Walking, item 2)")
    parser.add_argument("--map", action="store_true",
                        help="also the straight gait's step-to-step map (slow: ~12 steps)")
    parser.add_argument("--from", dest="source", metavar="DIR", default=None,
                        help="walk the best designs of a refine, robust or sweep directory")
    parser.add_argument("--top", type=int, default=None, metavar="N",
                        help=f"with --from: how many of its best designs (default {TOP})")
    add_output(parser, "--out", metavar="DIR", default=None, help="write the results here",
               files=_FILES, force_help="overwrite files in --out")
    add_output(parser, "--video", metavar="FILE", default=None,
                        help="one design: an animation of the walk (.gif, or .mp4 with "
                        "ffmpeg), MuJoCo's offscreen renderer")
    parser.add_argument("--camera", choices=("side", "iso", "track"), default="track")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(run=run)


def _options(args: argparse.Namespace) -> Any:
    from strider_jax.crosscheck.mjcf_tripod import TripodOptions
    from strider_jax.crosscheck.walk import WalkOptions

    tripod = tripod_options(TripodOptions, dt=args.dt_3d, t_max=args.t_max_3d,
                            friction=args.friction)
    return WalkOptions(tripod=tripod, settle=args.settle, reset_time=args.reset_time,
                       slip_tol=args.slip_tol, reset=args.reset, legs=args.legs)


def _target(args: argparse.Namespace, names: tuple[str, ...]) -> Any:
    from pathlib import Path

    if args.out is None:
        return None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {args.out!r} exists and is not a directory")
    return out  # existing files were refused (without --force) by main: claim_outputs


def run(args: argparse.Namespace) -> int:
    """Run the subcommand."""
    from strider_jax.crosscheck.walk import path_letters

    path_letters(args.path, args.steps)  # bad --path / --steps: error before any work
    with_from = [f for f, given in (("--video", args.video is not None),
                                    ("--camera", args.camera != "track")) if given]
    if args.source is not None and with_from:  # one design's animation: not of a table
        verb = "animates" if len(with_from) == 1 else "animate"
        raise ValueError(f"{' and '.join(with_from)} {verb} one design; not with --from")
    if args.source is None and args.top is not None:
        raise ValueError("--top needs --from DIR (how many of its best designs to walk)")
    options = _options(args)
    if args.source is not None:
        return _run_from(args, options)
    out = _target(args, ("walk.json", "steps.csv", "trace.csv", "path.png"))
    if args.video is not None:
        from pathlib import Path

        from strider_jax.crosscheck.render import prefer_headless_gl

        if Path(args.video).suffix.lower() not in (".gif", ".mp4"):
            raise ValueError(f"--video {args.video!r}: allowed extensions .gif, .mp4")
        prefer_headless_gl()
    enable_x64()
    from strider_jax.core.settings import design_and_config
    from strider_jax.crosscheck.walk import step_map, walk

    design, _ = design_and_config(settings_from_args(args))
    result = walk(design, steps=args.steps, path=args.path, options=options)
    report = result.to_json()
    if args.map:
        report["map"] = step_map(design, options).to_json()
    if out is not None:
        import json

        from strider_jax.cli._common import jsonable
        from strider_jax.plots.walk import walk_path_figure

        out.mkdir(parents=True, exist_ok=True)
        (out / "walk.json").write_text(json.dumps(jsonable(report), indent=2))
        result.table().to_csv(out / "steps.csv", index=False)
        result.trace().to_csv(out / "trace.csv", index=False)
        title = (f"walk from above: {result.steps_taken} of {args.steps} steps taken, "
                 f"end: {result.failure}")
        walk_path_figure(result.table(), result.trace(), title=title).savefig(
            out / "path.png", dpi=120)
    if args.video is not None:
        from strider_jax.crosscheck.render import render_walk, save_video

        frames, times = render_walk(result, camera=args.camera)
        report["video"] = str(save_video(frames, args.video))
    if args.json:
        print_json(report)
    else:
        _print(report)
        if args.video is not None:
            print(f"wrote {report['video']} ({len(frames)} frames, {times[-1]:.2f} s)")
    return 0


def _print(report: dict[str, Any]) -> None:
    print(f"steps taken {report['steps_taken']} of {report['steps_requested']}, "
          f"end: {report['failure']}, path {report['path'] or '-'}, "
          f"wall {report['wall_s']:.2f} s")
    print(f"{'step':>4} {'leg':>3} {'failure':>18} {'stride':>7} {'time':>6} {'head':>7} "
          f"{'d_head':>7} {'side_err':>8} {'ang_err':>7} {'impact':>7} {'slip':>7}")
    for s in report["steps"]:
        def f(key: str, fmt: str, s: dict[str, Any] = s) -> str:
            value = s.get(key)
            return format(value, fmt) if isinstance(value, int | float) else "-"

        print(f"{s['step']:>4} {s['letter']:>3} {s['failure']:>18} {f('stride', '7.3f')} "
              f"{f('step_time', '6.3f')} {f('heading_deg', '7.1f')} "
              f"{f('heading_change_deg', '7.1f')} {f('side_error', '8.3f')} "
              f"{f('angle_error_deg', '7.1f')} {f('impact_speed', '7.3f')} "
              f"{f('reset_slip', '7.4f')}")
    if "map" in report:
        m = report["map"]
        print(f"step-to-step map: {m['failure']}, max |eigenvalue| "
              f"{m['max_abs_eigenvalue']}, self-correcting: {m['self_correcting']}")


def _run_from(args: argparse.Namespace, options: Any) -> int:
    out = _target(args, ("walk.parquet",))
    enable_x64()
    from strider_jax.crosscheck.walk import walk_table

    table = walk_table(args.source, top=TOP if args.top is None else args.top,
                       steps=args.steps, path=args.path,
                       options=options, with_map=args.map)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        table.to_parquet(out / "walk.parquet", index=False)
    if args.json:
        print_json({"source": args.source, "steps": args.steps, "path": args.path,
                    "designs": table.to_dict(orient="records")})
    else:
        print(table.to_string(index=False))
    return 0
