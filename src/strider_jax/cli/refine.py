"""``strider refine``: gradient refinement of many starts at once (:mod:`strider_jax.refine`).

Starts come from a sweep results directory (``--from DIR``, the ``--top`` N ok designs by
cost, simulated with the sweep's dt, t_max, contact, control_hold and precision unless
``--set`` overrides them) or from ``--set``/``--design`` (one start, plus
``--starts N - 1`` random points of the box). Writes ``refine.parquet`` (one row per
start), ``refine.json`` (the simulation settings, which ``strider crosscheck --from``
reads), ``convergence.parquet`` (the log) and ``convergence.png`` to ``--out``; ``--force``
is needed to overwrite any of them. ``--method constrained`` (:mod:`~strider_jax.cli.refine_robust`)
and ``--method front`` (:mod:`~strider_jax.cli.refine_front`, which writes a results
directory and ``front.parquet`` instead) take the same starts.
"""

from __future__ import annotations

import argparse
from typing import Any

from strider_jax.cli._common import add_design_arguments, add_output
from strider_jax.refine.files import OUTPUTS, SETTINGS_FILE

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``strider refine``."""
    parser = subparsers.add_parser(
        "refine", help="refine designs by gradients (many starts at once)",
        description="Lower the Table 1 cost of many start designs at once by gradients "
        "through the simulation (box constraints by projection, per-start early stopping).",
    )
    parser.add_argument("--from", dest="source", metavar="DIR",
                        help="sweep results directory; starts are its best ok designs")
    parser.add_argument("--top", type=int, default=64, metavar="N",
                        help="with --from: how many of the best ok designs (default 64)")
    parser.add_argument("--starts", type=int, default=1, metavar="N",
                        help="without --from: the --set design plus N-1 random box points")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random starts")
    add_design_arguments(parser)
    parser.add_argument("--params", default=None, metavar="A,B,...",
                        help="free parameters (default l3,l4,c4,k; with --method constrained "
                        "l3,l4,c4,k,shank_angle0_deg,cg_offset)")
    parser.add_argument("--bounds", action="append", default=[], metavar="NAME=LO:HI",
                        help="box of a free parameter (repeatable; defaults documented in "
                        "strider_jax.refine.default_bounds)")
    parser.add_argument("--steps", type=int, default=100, metavar="S",
                        help="evaluations per start at most (default 100)")
    parser.add_argument("--optimizer", choices=("adam", "lbfgs"), default="lbfgs",
                        help="cost: the optimiser (default lbfgs)")
    parser.add_argument("--lr", type=float, default=0.02,
                        help="Adam step as a fraction of the box width (default 0.02)")
    parser.add_argument("--patience", type=int, default=15,
                        help="stop a start after this many steps without improvement")
    parser.add_argument("--chunk", type=int, default=None, metavar="B",
                        help="designs per compiled call (default: starts rounded up to 2^k)")
    # the files depend on --method: run() claims them itself, before any work
    add_output(parser, "--out", default="refine", metavar="DIR", files=(*OUTPUTS, SETTINGS_FILE),
               claimed=False, help="output directory (default ./refine)",
               force_help="overwrite the refinement files already in --out")
    parser.add_argument("--json", action="store_true", help="print a JSON summary")
    parser.add_argument("--method", choices=("cost", "constrained", "front"), default="cost",
                        help="cost: the Table 1 cost of the nominal design (optimizer adam or "
                        "lbfgs); constrained: robust_cost over --samples perturbed copies "
                        "with every copy's margins as constraints (augmented Lagrangian; "
                        "strider_jax.refine.robust); front: the Pareto front of valid robust "
                        "steps, --weights Chebyshev scalarisations of the --objective set "
                        "solved side by side with the same constraints "
                        "(strider_jax.analysis.front_refinement)")
    parser.add_argument("--objective", action="append", default=[], metavar="NAME:min|max",
                        help="front: an objective (repeat; default stride:max, "
                        "impact_speed:min, cg_height_change_abs:min, stability_margin:max)")
    parser.add_argument("--weights", type=int, default=8, metavar="K",
                        help="front: number of scalarisations (weight vectors, default 8)")
    parser.add_argument("--starts-per-weight", type=int, default=1, metavar="M",
                        help="front: starts each scalarisation runs from (default 1)")
    parser.add_argument("--samples", type=int, default=16, metavar="S",
                        help="constrained: perturbed copies per design (default 16)")
    parser.add_argument("--cvar", type=float, default=1.0, metavar="ALPHA",
                        help="constrained: CVaR level of robust_cost (default 1 = mean)")
    parser.add_argument("--tol", type=float, default=1e-4,
                        help="constrained: KKT residual at which a start stops (default 1e-4)")
    parser.add_argument("--derivatives", choices=("differences", "reverse", "forward"),
                        default=None,
                        help="constrained: how gradients are taken (default differences: "
                             "P + 1 forwards of the kernel engine; reverse: one reverse pass "
                             "of the XLA batch engine; forward: P tangents)")
    parser.set_defaults(run=run)
    _DEFAULTS.update({dest: parser.get_default(dest) for dest in METHOD_OPTIONS})


METHOD_OPTIONS: dict[str, tuple[str, ...]] = {
    "optimizer": ("cost",), "lr": ("cost",), "patience": ("cost",), "chunk": ("cost",),
    "samples": ("constrained", "front"), "cvar": ("constrained", "front"),
    "tol": ("constrained", "front"), "derivatives": ("constrained",),
    "objective": ("front",), "weights": ("front",), "starts_per_weight": ("front",),
}
"""The options that only some ``--method`` values read (the rest read all of them)."""

_DEFAULTS: dict[str, Any] = {}


def check_method_options(args: argparse.Namespace) -> None:
    """Refuse an option given (not at its default) that ``--method`` does not read.

    Raises:
        ValueError: naming the option and the methods that read it.
    """
    for dest, methods in METHOD_OPTIONS.items():
        if args.method not in methods and getattr(args, dest) != _DEFAULTS.get(dest):
            flag = "--" + dest.replace("_", "-")
            raise ValueError(f"{flag} applies to --method {' or '.join(methods)}, not to "
                             f"--method {args.method}")
    if args.method == "cost" and args.optimizer != "adam" and args.lr != _DEFAULTS.get("lr"):
        raise ValueError("--lr is the Adam step: it applies to --optimizer adam")


def run(args: argparse.Namespace) -> int:
    """Run ``strider refine``: ``--out`` refused if it holds a refinement (unless
    ``--force``) and locked for the run."""
    from strider_jax.sweep.lock import lock_folder
    from strider_jax.sweep.output import claim_output

    check_method_options(args)
    if args.method == "front":
        from strider_jax.cli.refine_front import FRONT_OUTPUTS

        files: tuple[str, ...] = FRONT_OUTPUTS
    else:
        files = (*OUTPUTS, SETTINGS_FILE)
    out = claim_output(args.out, force=args.force, files=files)
    with lock_folder(out, "strider refine"):
        return _refine(args)


def _refine(args: argparse.Namespace) -> int:
    from strider_jax.cli._common import enable_x64, settings_from_args

    if args.method == "constrained":
        from strider_jax.cli.refine_robust import run_constrained

        return run_constrained(args)
    if args.method == "front":
        from strider_jax.cli.refine_front import run_front

        return run_front(args)
    enable_x64()
    import time

    import numpy as np

    from strider_jax.cli._refine import finish, progress_log, write_outputs
    from strider_jax.core.design import stack_designs
    from strider_jax.core.params import parse_names
    from strider_jax.core.settings import design_and_config, parse_bounds
    from strider_jax.refine import (
        RefineSettings,
        convergence_frame,
        make_box,
        random_starts,
        refine,
        refinement_summary,
        refinement_table,
    )
    from strider_jax.refine.files import run_fields, write_settings
    from strider_jax.refine.starts import load_starts

    t0 = time.perf_counter()
    names = parse_names(args.params or "l3,l4,c4,k")
    bounds = parse_bounds(args.bounds)
    flat = settings_from_args(args)
    settings = RefineSettings(optimizer=args.optimizer, steps=args.steps,
                              learning_rate=args.lr, patience=args.patience, chunk=args.chunk)
    if args.source:
        if args.starts != 1:
            raise ValueError("--starts is for --set starts; with --from use --top")
        base, _ = design_and_config(flat)
        starts, design_id, sweep_settings = load_starts(args.source, args.top, base)
        _, config = design_and_config({**sweep_settings, **flat})
        starts = starts.astype(config.dtype)
    else:
        base, config = design_and_config(flat)
        if args.starts < 1:
            raise ValueError(f"--starts = {args.starts} is invalid; allowed: int >= 1")
        box = make_box(names, bounds, base)
        starts = stack_designs([base, *random_starts(box, base, args.starts - 1, args.seed)])
        design_id = np.arange(args.starts)
    log = progress_log(args.json)
    log(f"refining {len(design_id)} start(s) over {', '.join(names)} with {args.optimizer}")
    ref = refine(starts, names, bounds, config, settings, log=log)

    table = refinement_table(ref, design_id)
    paths = write_outputs(args.out, table, convergence_frame(ref.run), ref.best,
                          title=f"refine ({args.optimizer})")
    write_settings(args.out, config, method="cost", optimizer=args.optimizer,
                   params=list(names), **run_fields(ref.run.box, ref.settings, args))
    summary = refinement_summary(ref, table)
    best = summary.pop("best")
    summary = {"optimizer": args.optimizer, **summary, **paths,
               "wall_s": time.perf_counter() - t0, "best": best}
    return finish(summary, args.json, _print_summary)


def _print_summary(summary: dict[str, Any]) -> None:
    from strider_jax.cli._refine import print_summary

    def describe(best: dict[str, Any]) -> tuple[str, Any, list[str]]:
        headline = (f"best: start {best['start_id']} (design {best['design_id']}), cost "
                    f"{best['start_cost']:.6g} -> {best['cost']:.6g} in {best['iterations']} "
                    f"steps ({best['stop']}; "
                    f"{'a valid step' if best['valid'] else 'not a valid step'})")
        terms = [f"  {name:>18s} = {value:.6g}" for name, value in best["terms"].items()]
        return headline, best["design"], terms

    print_summary(summary, f"starts: {summary['starts']} ({summary['ok_starts']} ok, "
                  f"{summary['valid_starts']} valid), improved: {summary['improved']}, "
                  f"valid after: {summary['valid']}, wall {summary['wall_s']:.1f} s",
                  "no ok design: nothing can win", describe)
