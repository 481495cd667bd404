"""``strider report DIR --out report.html``: one self-contained HTML page of a sweep.

The page opens with the answer (the best designs, valid steps first, with their margins,
``p_valid`` and ``robust_cost`` from ``--robust DIR2`` (a ``strider robust`` output) or
evaluated with ``--robust-samples S``, and a strobe picture of the best step), then the
paper comparison, then the sweep summary, heatmaps, the pairs figure, the best designs and
Sobol indices over the sweep's box (all embedded, base64 PNG); with ``--compare DIR2``
(repeatable) also the comparison with sweeps of the same designs under another model, e.g.
``sweeps/paper_grid_lenient.toml`` against ``sweeps/paper_grid_liftoff.toml``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from strider_jax.cli._common import add_output

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register ``strider report``."""
    parser = subparsers.add_parser("report", help="one-page HTML report of a sweep",
                                   description=__doc__)
    parser.add_argument("dir", metavar="DIR", help="sweep results directory")
    add_output(parser, "--out", required=True, metavar="F.html", help="HTML file to write",
               force_help="overwrite an existing F.html")
    parser.add_argument("--sobol-n", type=int, default=128,
                        help="Sobol base samples over the sweep's box, a power of two "
                             "(default 128; 0 skips)")
    parser.add_argument("--paper-n", type=int, default=21,
                        help="designs per paper one-at-a-time study (default 21; 0 skips)")
    parser.add_argument("--compare", action="append", default=[], metavar="DIR2",
                        help="a sweep of the same designs under another model (e.g. "
                             "contact=liftoff) to compare with; repeatable")
    parser.add_argument("--robust", metavar="DIR2",
                        help="output directory of strider robust for the answer")
    parser.add_argument("--robust-samples", type=int, default=0, metavar="S",
                        help="without --robust: perturbed copies per design evaluated for "
                             "the answer (default 0: nominal margins only)")
    parser.add_argument("--robust-top", type=int, default=5, metavar="N",
                        help="designs in the answer (default 5)")
    parser.add_argument("--no-strobe", action="store_true",
                        help="leave out the strobe picture of the best step")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Write the report."""
    from strider_jax.cli._common import enable_x64
    from strider_jax.core.params import check_sobol_n

    if args.sobol_n != 0:  # 0: no Sobol section
        check_sobol_n(args.sobol_n, "--sobol-n")
    if args.paper_n != 0 and args.paper_n < 3:
        raise ValueError(f"--paper-n = {args.paper_n} is invalid; allowed: 0 or >= 3")
    if args.robust_samples < 0:
        raise ValueError(f"--robust-samples = {args.robust_samples} is invalid; allowed: >= 0")
    if args.robust_top < 1:
        raise ValueError(f"--robust-top = {args.robust_top} is invalid; allowed: >= 1")
    from strider_jax.sweep.output import claim_output

    for directory in (args.dir, *args.compare, *([args.robust] if args.robust else [])):
        if not Path(directory).is_dir():
            raise ValueError(f"directory {directory!r} does not exist")
    if args.robust:
        from strider_jax.analysis.front import check_robust_source

        check_robust_source(args.robust, args.dir)
    claim_output(args.out, force=args.force)
    enable_x64()  # the input is checked: now load JAX and the results
    from strider_jax.analysis.front import load_robust_table
    from strider_jax.analysis.robustness import load_robust
    from strider_jax.cli.plot import load_sweep
    from strider_jax.report.page import build_report, model_name
    from strider_jax.sweep.results import partial_note

    frame, manifest = load_sweep(args.dir)
    if args.robust:  # its designs are the sweep's, with the same parameters
        load_robust_table(args.robust, args.dir, frame)
    robust = load_robust(args.robust) if args.robust else None
    others = {}
    for directory in args.compare:
        other, other_manifest = load_sweep(directory)
        name = model_name(directory, other_manifest)
        if name in others or name == model_name(args.dir, manifest):
            name = f"{name} [{len(others) + 1}]"
        others[name] = other
    note = partial_note(args.dir)
    if note:
        print(note, flush=True)
    path = build_report(args.dir, args.out, args.sobol_n, args.paper_n, frame=frame,
                        manifest=manifest, compare=others or None, robust=robust,
                        robust_samples=args.robust_samples, robust_top=args.robust_top,
                        strobe=not args.no_strobe, progress=not args.quiet, note=note)
    print(f"wrote {path}")
    return 0
