"""``strider robust DIR --top N --samples S --out DIR2``: robustness of a sweep's best designs.

The ``N`` best designs of the sweep in ``DIR`` (valid steps first, then by cost) are each
simulated as ``S`` perturbed copies (tolerances: the spec's ``[tolerances]`` table, else the
defaults of ``strider_jax.robust.tolerances.Tolerances``; common random numbers from ``--seed``),
in the sweep's own contact mode. Prints ``p_valid`` (fraction of valid copies),
``robust_cost`` (mean, or CVaR with ``--cvar``, of the copies' Table 1 cost plus the
margin penalty of ``strider_jax.analysis.robustness``) and each margin's nominal, worst
and mean value;
writes ``DIR2/robust.parquet`` and ``DIR2/robust.json``.
"""

from __future__ import annotations

import argparse
from typing import Any

from strider_jax.cli._common import add_output

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``strider robust``."""
    parser = subparsers.add_parser("robust", help="robustness of a sweep's best designs "
                                   "to tolerances", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dir", metavar="DIR", help="sweep results directory")
    parser.add_argument("--top", type=int, default=10, metavar="N",
                        help="how many of the best designs (default 10)")
    parser.add_argument("--samples", type=int, default=64, metavar="S",
                        help="perturbed copies per design (default 64)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the draws (default 0)")
    parser.add_argument("--cvar", type=float, default=1.0, metavar="ALPHA",
                        help="robust_cost = mean of the worst ALPHA fraction of the copies "
                             "(default 1: the mean)")
    add_output(parser, "--out", required=True, metavar="DIR2", folder=True,
               help="output directory", force_help="overwrite an existing --out")
    parser.add_argument("--json", action="store_true", help="print the designs as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate, write and print."""
    from strider_jax.analysis.robustness import (
        check_out,
        records,
        robust_designs_of_sweep,
        write_robust,
    )
    from strider_jax.cli._common import enable_x64, print_json
    from strider_jax.robust.perturb import check_samples
    from strider_jax.robust.settings import check_cvar
    from strider_jax.sweep import load_manifest

    check_samples(args.samples)
    check_cvar(args.cvar)
    if args.top < 1:
        raise ValueError(f"--top = {args.top} is invalid; allowed: an integer >= 1")
    check_out(args.out, args.force)
    manifest = load_manifest(args.dir)
    enable_x64()
    frame = robust_designs_of_sweep(args.dir, args.top, args.samples, args.seed, args.cvar)
    path = write_robust(frame, args.out, args.force)
    axes = list(manifest.get("axes", [])) or None
    designs = records(frame, axes)
    if args.json:
        print_json({**frame.attrs, "dir": args.dir, "designs": designs})
        return 0
    if frame.attrs["note"]:
        print(frame.attrs["note"])
    print(f"{manifest.get('name')}: {len(designs)} designs x {args.samples} copies "
          f"({frame.attrs['contact']} contact, seed {args.seed}, cvar {args.cvar:g})")
    for d in designs:
        params = ", ".join(f"{k}={v:.4g}" for k, v in d["params"].items())
        worst = min(d["margins"], key=lambda m: d["margins"][m]["p"])
        print(f"  design {d['design_id']}: p_valid {d['p_valid']:.3f}, robust_cost "
              f"{d['robust_cost']:.4g} (nominal cost {d['cost']:.4g}, valid {d['valid']}); "
              f"weakest {worst} (p {d['margins'][worst]['p']:.2f}); {params}")
    print(f"wrote {path}")
    return 0
