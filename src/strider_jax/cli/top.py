"""``strider top DIR``: the best designs of a sweep by cost or any metric."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``strider top``."""
    parser = subparsers.add_parser(
        "top", help="best designs of a sweep",
        description="The N best rows of a results directory: valid steps (every margin_* > "
        "0) first, then by cost (default) or any metric, smallest first unless --desc; only "
        "successful steps unless --all.",
    )
    parser.add_argument("dir", metavar="DIR", help="results directory of strider sweep")
    parser.add_argument("-n", type=int, default=10, metavar="N", help="how many (default 10)")
    parser.add_argument("--by", default="cost", metavar="METRIC",
                        help="metric to rank by (default cost)")
    parser.add_argument("--desc", action="store_true", help="largest first")
    parser.add_argument("--all", action="store_true", help="include failed steps")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the ranked rows; a partial sweep says so first (the first line, the first keys
    of --json)."""
    from strider_jax.cli._common import print_json
    from strider_jax.sweep import failure_counts, load_manifest, top_designs
    from strider_jax.sweep.results import completeness
    from strider_jax.sweep.summary import COST_COLUMNS, cost_weights_text, format_rows

    manifest = load_manifest(args.dir)
    rows = top_designs(args.dir, args.n, args.by, ascending=not args.desc, ok_only=not args.all)
    part = completeness(args.dir)
    axes = list(manifest.get("axes", []))
    if args.json:
        records = rows.astype({"failure": str}).to_dict("records") if len(rows) else []
        print_json({"partial": not part.complete, "note": part.note(), "dir": args.dir,
                    "by": args.by, "descending": args.desc,
                    "missing_chunks": list(part.missing), "rows": records})
        return 0
    if part.note():
        print(part.note())
    if rows.empty:
        print(f"{args.dir}: no {'rows' if args.all else 'successful designs'} yet")
        return 0
    cols = ["design_id", *axes, args.by, "p_valid", "robust_cost", *COST_COLUMNS, "step_time",
            "stride", "valid", "failure"]
    counts = failure_counts(args.dir)
    n_valid = int(rows["valid"].sum()) if "valid" in rows else 0
    print(f"{manifest.get('name')}: {counts['valid']} valid of {counts['failures'].get('ok', 0)}"
          f" ok of {counts['rows']}; best {len(rows)} by {args.by} "
          f"({'largest' if args.desc else 'smallest'} first, valid steps first; "
          f"{n_valid} of them valid)" + (f"; {cost_weights_text(rows)}" if args.by == "cost"
                                         else ""))
    print(format_rows(rows, cols))
    return 0
