"""``strider plot``: heatmaps, pair plots and one-at-a-time studies of a sweep; one step.

    strider plot heatmap DIR --x l3 --y c4 [--metric cost] [--reduce min|...|at:NAME=VALUE]
                         --out F.png
    strider plot pairs DIR [--metric cost] [--reduce min] --out F.png
    strider plot oat DIR --param l3 [--at NAME=VALUE ...] [--curves 6] --out F.png
    strider plot front DIR [--objective NAME:min|max ...] [--robust DIR2] --out F.png
    strider plot step [--set NAME=VALUE ...] [--design F.toml] --out F.png [--gif F.gif]
                      [--interval 0.1] [--frame-dt 0.02] [--fps 25]
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from strider_jax.cli._common import add_design_arguments, add_output, settings_from_args

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``strider plot`` and its four kinds."""
    parser = subparsers.add_parser("plot", help="figures of a sweep directory or of one step",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")

    def common(p: argparse.ArgumentParser, sweep: bool = True) -> None:
        if sweep:
            p.add_argument("dir", metavar="DIR", help="sweep results directory")
        add_output(p, "--out", required=True, metavar="F.png", help="output image file")
        p.add_argument("--dpi", type=int, default=120, help="resolution (default 120)")

    hm = kinds.add_parser("heatmap", help="a metric over two swept axes")
    common(hm)
    hm.add_argument("--x", required=True, help="horizontal-axis parameter")
    hm.add_argument("--y", required=True, help="vertical-axis parameter")
    _metric_args(hm)
    hm.add_argument("--linear", action="store_true", help="linear colour scale for the cost")

    pairs = kinds.add_parser("pairs", help="every pair of swept axes in one corner figure")
    common(pairs)
    _metric_args(pairs)

    oat = kinds.add_parser("oat", help="one-at-a-time study of a parameter (paper Figs 8-13)")
    common(oat)
    oat.add_argument("--param", required=True, help="the varied parameter")
    oat.add_argument("--at", action="append", default=[], metavar="NAME=VALUE",
                     help="value of another swept axis (default: the lowest-cost design's)")
    oat.add_argument("--curves", type=int, default=6, help="time histories drawn (default 6)")

    fr = kinds.add_parser("front", help="the Pareto front: every pair of objectives")
    common(fr)
    fr.add_argument("--objective", action="append", default=[], metavar="NAME:min|max",
                    help="an objective (default: those of strider front)")
    fr.add_argument("--robust", metavar="DIR2", default=None,
                    help="strider robust --out DIR2 of this sweep: colour by p_valid")

    step = kinds.add_parser("step", help="stick-figure strobe of one step (paper Fig. 7)")
    common(step, sweep=False)
    add_design_arguments(step)
    add_output(step, "--gif", metavar="F.gif", help="also write an animation")
    step.add_argument("--interval", type=float, default=0.1, help="strobe spacing [s]")
    step.add_argument("--frame-dt", type=float, default=0.02,
                      help="simulated time between GIF frames [s] (default 0.02)")
    step.add_argument("--fps", type=int, default=25, help="GIF frames per second (default 25)")
    parser.set_defaults(run=run)


def _metric_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--metric", default="cost", help="metric shown (default cost)")
    p.add_argument("--reduce", action="append",
                   help="reduction of the other axes: min|max|mean|median|best|"
                        "at:NAME=VALUE[,NAME=VALUE] (default min; at: may repeat, "
                        "--reduce at:c4=0.3 --reduce at:k=10 = at:c4=0.3,k=10)")


def reduce_text(given: list[str] | None) -> str:
    """The one ``--reduce`` of the repeated option: ``min`` when none is given, several
    ``at:`` fixings merged into one.

    Raises:
        ValueError: two reductions that are not both ``at:``.
    """
    if not given:
        return "min"
    if len(given) == 1:
        return given[0]
    if not all(text.startswith("at:") for text in given):
        raise ValueError(f"--reduce is given {len(given)} times ({', '.join(given)}); give "
                         "one reduction, or only at:NAME=VALUE fixings (they merge)")
    return "at:" + ",".join(text[3:] for text in given)


def load_sweep(directory: str) -> tuple[Any, dict[str, Any]]:
    """The results table and manifest of a sweep directory.

    Raises:
        ValueError: the directory does not exist or holds no results.
    """
    path = Path(directory)
    if not path.is_dir():
        raise ValueError(f"sweep directory {directory!r} does not exist")
    from strider_jax import sweep

    frame = sweep.load(path)
    if len(frame) == 0:
        raise ValueError(f"sweep directory {directory!r} holds no results yet")
    return frame, dict(sweep.load_manifest(path))


def load_trajectories(directory: str) -> Any | None:
    """The stored long-format trajectories of a sweep, or None if it kept none."""
    from strider_jax import sweep

    try:
        traj = sweep.load_trajectories(Path(directory))
    except (FileNotFoundError, ValueError):
        return None
    return traj if traj is not None and len(traj) else None


def _save(fig: Any, out: str, dpi: int, directory: str | None = None) -> None:
    """Write ``fig``; a figure of a partial sweep (``directory``) says so, in a line above
    the figure (the saved image grows to hold it, clear of the titles) and first on
    stdout."""
    note = None
    if directory is not None:
        from strider_jax.sweep.results import partial_note

        note = partial_note(directory)
    if note:
        print(note)
        fig.text(0.005, 1.0, note, ha="left", va="bottom", fontsize=7, color="firebrick")
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight" if note else None)
    print(f"wrote {path}")


def run(args: argparse.Namespace) -> int:
    """Draw the requested figure (JAX loads only where a figure simulates designs)."""
    if args.dpi < 10 or args.dpi > 1200:
        raise ValueError(f"--dpi = {args.dpi} is invalid; allowed range [10, 1200]")
    if hasattr(args, "reduce"):
        args.reduce = reduce_text(args.reduce)
    if args.kind == "step":
        return _run_step(args)
    if args.kind == "front":
        from strider_jax.analysis.front import front_of_sweep, parse_objectives, precheck
        from strider_jax.plots.front import front_figure

        objectives = parse_objectives(args.objective)
        precheck(args.dir, objectives, args.robust)
        front = front_of_sweep(args.dir, objectives, args.robust)
        _save(front_figure(front.valid, front.designs, front.objectives), args.out, args.dpi,
              args.dir)
        return 0
    frame, manifest = load_sweep(args.dir)
    from strider_jax.plots._common import swept_axes

    axes = swept_axes(frame, manifest)
    if args.kind == "heatmap":
        from strider_jax.plots.heatmap import heatmap_figure

        fig = heatmap_figure(frame, args.x, args.y, args.metric, args.reduce,
                             log=False if args.linear else None, others=axes)
    elif args.kind == "pairs":
        from strider_jax.plots.pairs import pairs_figure

        fig = pairs_figure(frame, axes, args.metric, args.reduce)
    else:
        fig = _oat(args, frame, manifest, axes)
    _save(fig, args.out, args.dpi, args.dir)
    return 0


def _oat(args: argparse.Namespace, frame: Any, manifest: dict[str, Any], axes: list[str]) -> Any:
    from strider_jax.core.settings import parse_assignments
    from strider_jax.plots.oat import curve_ids, oat_figure, oat_rows

    if args.curves < 0:
        raise ValueError(f"--curves = {args.curves} is invalid; allowed: >= 0")
    at = parse_assignments(args.at)
    rows = oat_rows(frame, args.param, at, axes)
    traj = load_trajectories(args.dir)
    if args.curves and not curve_ids(rows, traj, args.curves):
        ids = curve_ids(rows, rows[["design_id"]], args.curves)
        picked = rows[rows["design_id"].isin(ids)]
        print(f"no stored trajectories for this study: simulating {len(picked)} designs again")
        from strider_jax.cli._common import enable_x64

        enable_x64()
        from strider_jax.analysis.studies import sweep_config
        from strider_jax.tables.kinematics import simulate_rows

        traj = simulate_rows(picked, sweep_config(manifest))
    return oat_figure(frame, args.param, traj, at, args.curves, axes=axes)


def _run_step(args: argparse.Namespace) -> int:
    from strider_jax.cli._common import enable_x64
    from strider_jax.core.settings import check_settings

    if args.gif and not (1 <= args.fps <= 100):
        raise ValueError(f"fps = {args.fps!r} is invalid; allowed: int in [1, 100]")
    check_settings(settings_from_args(args))
    enable_x64()
    from strider_jax.core.settings import design_and_config
    from strider_jax.plots.step import step_animation, step_figure
    from strider_jax.tables.kinematics import simulate_frames

    design, config = design_and_config(settings_from_args(args))
    frames = simulate_frames(design, config)
    _save(step_figure(frames, args.interval), args.out, args.dpi)
    if args.gif:
        Path(args.gif).parent.mkdir(parents=True, exist_ok=True)
        print(f"wrote {step_animation(frames, args.gif, args.frame_dt, args.fps)}")
    return 0
