"""``strider sensitivity``: local (autodiff) and global (Sobol) sensitivity.

    strider sensitivity local [--set NAME=VALUE ...] [--design F.toml] [--mode fwd|rev]
                              [--params l3,c4,...] [--metrics cost,...] [--json] [--out F.png]
    strider sensitivity sobol SPEC.toml [--n 256] [--seed 0] [--failed auto|penalty|
                              drop-blocks|error] [--second-order] [--metrics ...] [--json]
                              [--out F.png] [--csv F.csv]

Local: the Jacobian of every metric w.r.t. every continuous parameter at one design,
shown as elasticities d ln metric / d ln param. ``--json`` prints {"design", "jacobian",
"elasticity"} in SI units (angles in the units of their parameter names).

Sobol: first-order and total indices with bootstrap confidence intervals over the
spec's box (each axis's range). Failed designs: ``auto`` uses the failure penalty for the
cost and drops whole Saltelli blocks holding a failure for every other metric; the
failure indicator ``failed`` is always analysed on every sample.
"""

from __future__ import annotations

import argparse
import math
from typing import TYPE_CHECKING, Any, NoReturn

from strider_jax.cli._common import (
    add_design_arguments,
    add_output,
    print_json,
    settings_from_args,
)

if TYPE_CHECKING:
    from strider_jax.core.failure import Failure

__all__ = ["add_parser", "run"]

_TABLE_METRICS = "cost,step_time,stride,step_speed,max_clearance,impact_vy"


def add_parser(subparsers: Any) -> None:
    """Register ``strider sensitivity local|sobol``."""
    parser = subparsers.add_parser("sensitivity", help="local and global sensitivity",
                                   description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    kinds = parser.add_subparsers(dest="kind", required=True, metavar="KIND")
    local = kinds.add_parser("local", help="autodiff Jacobian and elasticities at one design")
    add_design_arguments(local)
    local.add_argument("--mode", default="fwd", choices=("fwd", "rev"),
                       help="jax.jacfwd (default) or jax.jacrev (runs without early exit)")
    local.add_argument("--params", help="comma-separated parameters (default: every "
                       "parameter with a finite value)")
    local.add_argument("--metrics", default=_TABLE_METRICS,
                       help=f"metrics of the printed table and chart (default {_TABLE_METRICS})")
    local.add_argument("--json", action="store_true", help="print one JSON object")
    add_output(local, "--out", metavar="F.png", help="bar chart of the elasticities")
    sobol = kinds.add_parser("sobol", help="Sobol indices over a spec's box")
    sobol.add_argument("spec", metavar="SPEC", help="sweep spec (TOML); its axes give the box")
    sobol.add_argument("--n", type=int, default=256,
                       help="base samples, a power of two (default 256): n (D + 2) designs")
    sobol.add_argument("--seed", type=int, default=0, help="sampling seed (default 0)")
    sobol.add_argument("--failed", default="auto",
                       choices=("auto", "penalty", "drop-blocks", "error"),
                       help="handling of failed designs (default auto)")
    sobol.add_argument("--second-order", action="store_true",
                       help="also draw the second-order samples (n (2D + 2) designs)")
    sobol.add_argument("--metrics", help="comma-separated metrics (default: every metric)")
    sobol.add_argument("--chunk", type=int, default=4096, help="designs per engine call")
    sobol.add_argument("--json", action="store_true", help="print one JSON object")
    add_output(sobol, "--out", metavar="F.png", help="bar chart of the indices")
    add_output(sobol, "--csv", metavar="F.csv", help="write the index table")
    parser.set_defaults(run=run)


def _names(text: str | None, known: tuple[str, ...], what: str) -> list[str] | None:
    if text is None:
        return None
    names = [t.strip() for t in text.split(",") if t.strip()]
    for name in names:
        if name not in known:
            raise ValueError(f"unknown {what} {name!r}; known: {', '.join(known)}")
    if not names:
        raise ValueError(f"no {what}s given")
    return names


def run(args: argparse.Namespace) -> int:
    """Run the requested analysis."""
    from strider_jax.cli._common import enable_x64
    from strider_jax.core.params import check_sobol_n

    if args.kind == "sobol":
        check_sobol_n(args.n, "--n")
    enable_x64()
    return _local(args) if args.kind == "local" else _sobol(args)


def _fmt(v: float) -> str:
    return "       -" if not math.isfinite(v) else f"{v:+8.3f}"


def _refuse_failed(failure: Failure) -> NoReturn:
    raise ValueError(f"the design fails ({failure.label}: {failure.message}); "
                     "the sensitivity of a failed step is not defined")


def _local(args: argparse.Namespace) -> int:
    from strider_jax.analysis.sensitivity import local_sensitivity
    from strider_jax.core.failure import Failure
    from strider_jax.core.names import METRIC_NAMES
    from strider_jax.core.params import parse_names
    from strider_jax.core.settings import design_and_config
    from strider_jax.physics.start import start_pose

    design, config = design_and_config(settings_from_args(args))
    params = None if args.params is None else parse_names(args.params)
    metrics = _names(args.metrics, METRIC_NAMES, "metric")
    if not bool(start_pose(design.astype(config.dtype)).feasible):  # before the compile
        _refuse_failed(Failure.INFEASIBLE_START)
    sens = local_sensitivity(design, config, params, args.mode)
    if sens.failure is not Failure.OK:
        _refuse_failed(sens.failure)
    if args.out:
        from pathlib import Path

        from strider_jax.plots.sensitivity import elasticity_figure

        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        elasticity_figure(sens.table(), metrics).savefig(args.out, dpi=120)
    if args.json:
        print_json(sens.to_json())
        return 0
    table = sens.table().loc[metrics]
    print("elasticity d ln metric / d ln param at the design ('-': undefined, p or m = 0)")
    print(f"{'param':>18} {'value':>10} " + " ".join(f"{m[:8]:>8}" for m in metrics))
    for p in sens.params:
        row = " ".join(_fmt(float(table.loc[m, p])) for m in metrics)
        print(f"{p:>18} {sens.design[p]:>10.4g} {row}")
    print(f"{'metric value':>29} " + " ".join(
        f"{float(sens.values[sens.metrics.index(m)]):>8.3g}" for m in metrics))
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _sobol(args: argparse.Namespace) -> int:
    from strider_jax.analysis.sensitivity import box_from_spec, sobol_analysis
    from strider_jax.core.names import METRIC_NAMES

    box, fixed, config = box_from_spec(args.spec)
    outputs = _names(args.metrics, METRIC_NAMES, "metric")
    if args.chunk < 1:
        raise ValueError(f"--chunk = {args.chunk} is invalid; allowed: >= 1")
    result, _ = sobol_analysis(box, args.n, fixed, config, outputs, args.failed,
                               args.second_order, args.seed, args.chunk)
    table = result.table()
    if args.csv:
        table.to_csv(args.csv, index=False)
    if args.out:
        from pathlib import Path

        from strider_jax.plots.sensitivity import sobol_figure

        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        shown = [o for o in ("failed", "cost", "step_time", "max_clearance", "impact_vy",
                             "stride") if o in result.indices]
        sobol_figure(table, shown or None, result.conf_level).savefig(args.out, dpi=120)
    if args.json:
        print_json(result.to_json())
        return 0
    ranges = [f"{n} in [{lo:g}, {hi:g}]"
              for n, lo, hi in zip(box.names, box.low, box.high, strict=True)]
    print(f"Sobol indices over {', '.join(ranges)}")
    print(f"{result.n_designs} designs (n = {result.n}), {result.n_failed} failed: "
          + ", ".join(f"{k} {v}" for k, v in result.failure_counts.items() if v))
    print(f"{'output':>20} {'param':>16} {'S1':>8} {'+-':>6} {'ST':>8} {'+-':>6}  policy")
    for _, r in table.iterrows():
        flag = "" if r.reliable else "  UNRELIABLE"
        print(f"{r.output:>20} {r.param:>16} {r.S1:8.3f} {r.S1_conf:6.3f} {r.ST:8.3f} "
              f"{r.ST_conf:6.3f}  {r.policy} ({r.blocks_used}/{result.n} blocks){flag}")
    if not table["reliable"].all():
        print("UNRELIABLE: too few complete Saltelli blocks (failed designs); raise --n, "
              "narrow the box, or use --failed penalty")
    for out, why in result.skipped.items():
        print(f"{out:>20}: not estimated ({why})")
    return 0
