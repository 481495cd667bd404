"""``strider crosscheck``: the planar JAX model against MuJoCo (planar chain in MuJoCo C and
MJX) or against the 3D tripod with ground contact, as a table, JSON and overlay plots."""

from __future__ import annotations

import argparse
import math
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


TOP = 20
"""Default ``--top``: the best designs of ``--from`` to confirm in 3D."""


_3D_DEFAULTS = {"engine": "auto", "t_max_3d": 2.0, "dt_3d": 5e-4, "foot_radius": 0.02,
                "max_lean_deg": 45.0, "friction": 1.0, "stance_half_width": None,
                "no_swing_contact": False}
_PLANAR_DEFAULTS = {"engines": "c,mjx64,mjx32", "dt_study": False}
_MODEL_FLAGS = {  # per --model, the flags of the other model: (flag, dest, default)
    "planar": [("--" + k.replace("_", "-"), k, v) for k, v in _3D_DEFAULTS.items()],
    "3d": [("--" + k.replace("_", "-"), k, v) for k, v in _PLANAR_DEFAULTS.items()]}


def add_parser(subparsers: Any) -> None:
    """Register the ``crosscheck`` subcommand."""
    parser = subparsers.add_parser(
        "crosscheck", help="cross-check the planar model with MuJoCo / MJX",
        description=(
            "planar: the JAX model (zero-order hold) against the same chain in MuJoCo C "
            "(f64) and vmapped MJX (f64, f32). 3d: the whole tripod with sphere feet on a "
            "floor, released by the same start rule, against the planar model."),
    )
    add_design_arguments(parser)
    parser.add_argument("--model", choices=("planar", "3d"), default="planar")
    parser.add_argument("--n", type=int, default=1, metavar="N",
                        help="number of designs: the --set design, then N-1 more (--sample)")
    parser.add_argument("--sample", choices=("perturb", "random", "grid"), default=None,
                        help="extra designs: perturb (+-20%% lengths, CGs, masses, gains; "
                        "planar default), random / grid over the paper's l3, l4, c4 box "
                        "(3d default: random; grid gives round(N^(1/3))^3 designs)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the extra designs")
    parser.add_argument("--engines", default=_PLANAR_DEFAULTS["engines"], metavar="LIST",
                        help="planar: comma list of c, mjx64, mjx32 (default all)")
    parser.add_argument("--engine", choices=("auto", "c", "mjx64", "mjx32"),
                        default=_3D_DEFAULTS["engine"],
                        help="3d: MuJoCo C (f64) or MJX; auto = mjx64 on a GPU, else c")
    parser.add_argument("--dt-study", action="store_true",
                        help="planar: also report zoh-vs-continuous difference against dt")
    parser.add_argument("--t-max-3d", type=float, default=_3D_DEFAULTS["t_max_3d"], metavar="S",
                        help="3d: simulated window [s]")
    parser.add_argument("--dt-3d", type=float, default=_3D_DEFAULTS["dt_3d"], metavar="S",
                        help="3d: MuJoCo timestep [s]")
    parser.add_argument("--foot-radius", type=float, default=_3D_DEFAULTS["foot_radius"],
                        metavar="M", help="3d: the sphere feet's radius [m]")
    parser.add_argument("--max-lean-deg", type=float, default=_3D_DEFAULTS["max_lean_deg"],
                        metavar="DEG",
                        help="3d: a touchdown leaning further forward is a fall")
    parser.add_argument("--friction", type=float, default=_3D_DEFAULTS["friction"],
                        metavar="MU", help="3d: the floor's friction coefficient")
    parser.add_argument("--stance-half-width", type=float, default=None, metavar="M",
                        help="3d: lateral stance-foot offset (default: equilateral triangle)")
    parser.add_argument("--no-swing-contact", action="store_true",
                        help="3d: the swing foot passes through the floor (planar assumption)")
    parser.add_argument("--from", dest="source", metavar="DIR", default=None,
                        help="3d: the best designs of a refine, robust or sweep output "
                        "directory (release pose included) instead of --set/--n")
    parser.add_argument("--top", type=int, default=None, metavar="N",
                        help=f"with --from: how many of its best designs (default {TOP})")
    parser.add_argument("--rel-tol", type=float, default=None, metavar="R",
                        help="with --from: a design is confirmed when it steps validly in "
                        "3D with step time and stride within R of the planar model "
                        "(default 0.05, crosscheck.confirm.REL_TOL)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_output(parser, "--plot", metavar="FILE.png", help="overlay plots of design 0",
               force_help="overwrite an existing --plot file")
    parser.set_defaults(run=run)


def _device() -> dict[str, Any]:
    import importlib.metadata as md

    import jax

    dev = jax.devices()[0]
    versions = {}
    for pkg in ("jax", "mujoco", "mujoco-mjx"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {"platform": dev.platform, "device_kind": getattr(dev, "device_kind", ""),
            "versions": versions}


def _f(x: Any, spec: str = ".3g") -> str:
    x = float(x)
    return "-" if not math.isfinite(x) else format(x, spec)


def _planar_table(summary: dict[str, Any]) -> str:
    totals = summary["total"]["engines"]
    engines = list(totals)
    head = ["id", "jax", "T_jax[s]"] + [f"|dq| {e}" for e in engines] + \
        [f"dT {e}" for e in engines]
    rows = [head]
    for d in summary["designs"]:
        rows.append([str(d["design_id"]), d["failure"], _f(d["step_time"], ".5f")]
                    + [_f(d["engines"][e]["max_angle_error_rad"], ".2e") for e in engines]
                    + [_f(d["engines"][e]["touchdown_time_error_s"], ".1e") for e in engines])
    rows.append(["max", "", ""]
                + [_f(totals[e]["max_angle_error_rad"], ".2e") for e in engines]
                + [_f(totals[e]["touchdown_time_error_s"], ".1e") for e in engines])
    return _format(rows)


def _tripod_table(summary: dict[str, Any], contact: str | None = None) -> str:
    """The 3D report's rows beside the planar model's; ``contact``: the planar contact,
    printed above them."""
    head = ["id", "planar", "3d", "T2d[s]", "T3d[s]", "stride2d", "stride3d", "lean2d",
            "lean3d", "slip[mm]", "ground[s]", "drag[mm]", "cost2d", "cost3d"]
    rows = [head]
    for d in summary["designs"]:
        p = d["planar"]
        rows.append([str(d["design_id"]), p["failure"], d["failure"], _f(p["step_time"], ".4f"),
                     _f(d["step_time"], ".4f"), _f(p["stride"], ".3f"), _f(d["stride"], ".3f"),
                     _f(p["end_lean_deg"], ".1f"), _f(d["end_lean_deg"], ".1f"),
                     _f(1e3 * d["stance_slip"], ".2f"), _f(d["swing_foot_ground_time"], ".3f"),
                     _f(1e3 * d["swing_foot_drag"], ".2f"), _f(p["cost"]), _f(d["cost"])])
    return (f"planar contact: {contact}\n" if contact else "") + _format(rows)


def _format(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) for r in rows)


def _run_planar(args: argparse.Namespace, design: Any, config: Any) -> dict[str, Any]:
    from strider_jax.crosscheck.planar import crosscheck_planar

    engines = [e.strip() for e in args.engines.split(",") if e.strip()]
    report = crosscheck_planar(design, config, engines=engines)
    summary = report.to_json()
    if args.dt_study:
        import jax

        from strider_jax.crosscheck.planar import control_hold_study

        single = jax.tree.map(lambda x: x[0], design)
        summary["zoh_vs_continuous"] = control_hold_study(single, config=config)
    if args.plot:
        from strider_jax.plots.crosscheck import planar_figure

        planar_figure(report).savefig(args.plot, dpi=120)
    return summary


def _run_tripod(args: argparse.Namespace, design: Any, config: Any) -> dict[str, Any]:

    from strider_jax.crosscheck.tripod import crosscheck_tripod

    options, engine = _tripod_options(args)
    report = crosscheck_tripod(design, options, engine=engine, planar_config=config)
    if args.plot:
        from strider_jax.plots.crosscheck import tripod_figure

        tripod_figure(report).savefig(args.plot, dpi=120)
    return {**report.to_json(), "planar_contact": config.contact.value}


def _tripod_options(args: argparse.Namespace) -> tuple[Any, str]:
    """The 3D tripod's options and engine (``auto``: MJX f64 on a GPU, else MuJoCo C)."""
    import jax

    from strider_jax.crosscheck.mjcf_tripod import TripodOptions

    options = tripod_options(TripodOptions, dt=args.dt_3d, t_max=args.t_max_3d,
                             foot_radius=args.foot_radius, friction=args.friction,
                             stance_half_width=args.stance_half_width,
                             max_lean_deg=args.max_lean_deg,
                             swing_contact=not args.no_swing_contact)
    engine = args.engine
    if engine == "auto":
        engine = "mjx64" if jax.devices()[0].platform == "gpu" else "c"
    return options, engine


def _run_from(args: argparse.Namespace, settings: dict[str, Any]) -> int:
    import time

    from strider_jax.crosscheck.confirm import crosscheck_from_dir

    start = time.perf_counter()
    options, engine = _tripod_options(args)
    tol = {} if args.rel_tol is None else {"rel_tol": args.rel_tol}  # else the library's
    js = crosscheck_from_dir(args.source, TOP if args.top is None else args.top, options,
                             engine, settings, **tol)
    js["wall_s"] = time.perf_counter() - start
    js["device"] = _device()
    if args.json:
        print_json(js)
        return 0
    print(_tripod_table(js))
    s = js["confirm"]["summary"]
    print(f"valid in 3D: {s['valid_3d']}/{s['designs']} ({js['source']['kind']} "
          f"{js['source']['path']}, planar contact {js['source']['contact']}); planar valid "
          f"{s['planar_valid']}; max |dT|/T {_f(s['max_step_time_rel_diff'] or math.nan)}, "
          f"max |ds|/s {_f(s['max_stride_rel_diff'] or math.nan)}")
    reasons = ", ".join(f"{k} {v}" for k, v in s["reasons"].items()) or "none"
    print(f"confirmed (valid in 3D, |dT|/T and |ds|/s <= {s['rel_tol']:g}): {s['confirmed']}/"
          f"{s['designs']}, target {s['target_fraction']:g} "
          f"{'met' if s['target_met'] else 'missed'}; not confirmed: {reasons}")
    print(f"[{js['device']['platform']} {js['device']['device_kind']}, {js['wall_s']:.1f} s]")
    return 0


def run(args: argparse.Namespace) -> int:
    """Run the subcommand."""
    enable_x64()
    import time

    from strider_jax.core.settings import design_and_config
    from strider_jax.crosscheck.designs import crosscheck_designs
    settings = settings_from_args(args)
    other = [flag for flag, dest, default in _MODEL_FLAGS[args.model]
             if getattr(args, dest) != default]
    if other:  # the other model's flags: they would change nothing here
        verb = "is" if len(other) == 1 else "are"
        raise ValueError(f"{', '.join(other)} {verb} for --model "
                         f"{'3d' if args.model == 'planar' else 'planar'}, not --model "
                         f"{args.model}")
    if args.source is not None:
        if args.model != "3d":
            raise ValueError("--from is for --model 3d")
        return _run_from(args, settings)
    given = [flag for flag, value in (("--top", args.top), ("--rel-tol", args.rel_tol))
             if value is not None]
    if given:  # they choose and judge the designs of --from; alone they would do nothing
        verb = "needs" if len(given) == 1 else "need"
        raise ValueError(f"{' and '.join(given)} {verb} --from DIR (the 3D confirmation of a "
                         "sweep's, refine's or robust's best designs)")
    if args.model == "3d" and "contact" not in settings:  # the planar model the 3D one is
        settings = {**settings, "contact": "lenient" if args.no_swing_contact else "liftoff"}
    base, config = design_and_config(settings)  # (a swing foot through the floor: lenient)
    design = crosscheck_designs(base, args.n, args.sample, args.model, args.seed, config.dtype)
    start = time.perf_counter()
    if args.model == "planar":
        summary = _run_planar(args, design, config)
    else:
        summary = _run_tripod(args, design, config)
    summary["wall_s"] = time.perf_counter() - start
    summary["device"] = _device()
    if args.json:
        print_json(summary)
        return 0
    print(_planar_table(summary) if args.model == "planar"
          else _tripod_table(summary, summary["planar_contact"]))
    total = summary["total"]
    if args.model == "planar":
        for name, t in total["engines"].items():
            print(f"{name}: max |dq| = {_f(t['max_angle_error_rad'], '.2e')} rad, "
                  f"max |dT| = {_f(t['touchdown_time_error_s'], '.2e')} s, "
                  f"outcome mismatches {t['outcome_mismatches']}")
        if "zoh_vs_continuous" in summary:
            study = summary["zoh_vs_continuous"]
            for row in study["rows"]:
                print(f"dt = {row['dt']:.1e} s: zoh vs continuous max |dq| = "
                      f"{row['max_angle_diff_rad']:.2e} rad, dT = {row['step_time_diff_s']:.2e} s")
            print(f"order in dt: {study['order']:.2f}")
    else:
        rank = total["cost_rank_correlation"]
        print(f"stepped in 3D: {total['stepped']}/{total['designs']}, planar ok: "
              f"{total['planar_ok']}, both: {total['both_ok']}; outcome disagreements: "
              f"{total['outcome_disagreements']}")
        print(f"Spearman(cost 3D, cost planar): all {rank['all']}, both stepped "
              f"{rank['both_stepped']}")
    device = summary["device"]
    print(f"[{device['platform']} {device['device_kind']}, {summary['wall_s']:.1f} s]")
    return 0
