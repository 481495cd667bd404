"""``strider front DIR``: the Pareto front of a sweep's valid designs."""

from __future__ import annotations

import argparse

from strider_jax.cli._common import add_output

__all__ = ["add_parser", "run", "format_front"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``strider front``."""
    parser = subparsers.add_parser(
        "front", help="Pareto front of a sweep's valid designs",
        description="The non-dominated valid designs of a results directory over the chosen "
        "objectives (default: stride:max, impact_speed:min, cg_height_change_abs:min, "
        "stability_margin:max; docs/model.md, Pareto front), and their hypervolume.",
    )
    parser.add_argument("dir", metavar="DIR", help="results directory of strider sweep")
    parser.add_argument("--objective", action="append", default=[], metavar="NAME:min|max",
                        help="an objective: any numeric column of the table (or impact_speed, "
                        "cg_height_change_abs; p_valid, robust_cost with --robust); repeat "
                        "for several (default: the four of docs/model.md)")
    parser.add_argument("--robust", metavar="DIR2", default=None,
                        help="strider robust --out DIR2 of this sweep: joins p_valid and "
                        "robust_cost")
    add_output(parser, "--out", metavar="DIR3", default=None,
               files=("front.parquet", "front.json"),  # analysis.front's FRONT_TABLE, _META
               help="write front.parquet and front.json (with the sweep's simulation "
               "settings) here, for strider crosscheck --model 3d --from DIR3",
               force_help="overwrite front.parquet / front.json in --out")
    parser.add_argument("-n", type=int, default=None, metavar="N",
                        help="print at most N designs, spread along the first objective "
                        "(default all; --json and --out always hold all)")
    parser.add_argument("--walk", type=int, default=None, metavar="N",
                        help="walk each front design N steps in the 3D tripod (strider walk's "
                        "defaults) and add steps_taken, walk_failure, walks and the straight "
                        "gait map's map_max_abs_eigenvalue (designs whose first step settles) to "
                        "the table (slow: seconds to minutes per design)")
    parser.add_argument("--walk-path", default="straight", metavar="PATH",
                        help="with --walk: straight | left | right | L/R letters for steps 2..N")
    parser.add_argument("--walk-reset", choices=("simulated", "ideal"), default="simulated",
                        help="with --walk: the posture reset simulated, or ideal (none)")
    parser.add_argument("--json", action="store_true", help="print the front as JSON")
    parser.set_defaults(run=run)


def format_front(front: object, limit: int | None = None) -> str:
    """The front as a short text table: id, objectives, p_valid where known, cost; at most
    ``limit`` rows spread along the first objective."""
    from strider_jax.analysis.front import spread_rows
    from strider_jax.sweep.summary import format_rows

    rows = spread_rows(front, limit)
    cols = ["design_id", *[o.name for o in front.objectives]]
    cols += [c for c in ("p_valid", "cost", "steps_taken", "walk_failure",
                         "map_max_abs_eigenvalue") if c in rows and c not in cols]
    cols += [a for a in front.axes if a in rows]
    return format_rows(rows, cols)


def run(args: argparse.Namespace) -> int:
    """Check the input (no JAX), compute, print and write the front; a partial sweep says
    so first (the first line, the first keys of --json and front.json)."""
    from strider_jax.analysis.front import front_of_sweep, parse_objectives, precheck, write_front
    from strider_jax.cli._common import print_json

    if args.n is not None and args.n < 1:
        raise ValueError(f"-n = {args.n} is invalid; allowed: an integer >= 1")
    objectives = parse_objectives(args.objective)
    if args.walk is not None:
        from strider_jax.core.gait import path_letters

        try:  # --walk N < 1, a bad --walk-path: before anything is read
            path_letters(args.walk_path, args.walk)
        except ValueError as err:
            raise ValueError(f"--walk {args.walk} --walk-path {args.walk_path!r}: {err}") from None
    precheck(args.dir, objectives, args.robust)
    front = front_of_sweep(args.dir, objectives, args.robust)
    if args.walk is not None:
        from strider_jax.analysis.front import with_walks
        from strider_jax.cli._common import enable_x64
        from strider_jax.crosscheck.walk import WalkOptions

        enable_x64()
        front = with_walks(front, args.walk, args.walk_path,
                           options=WalkOptions(reset=args.walk_reset))
    from strider_jax.sweep.results import completeness

    part = completeness(args.dir)
    note = part.note()
    partial = {"partial": not part.complete, "missing_chunks": list(part.missing), "note": note}
    if args.out is not None:
        from strider_jax.sweep.results import sweep_settings

        write_front(front, args.out, sweep_settings(args.dir), extra=partial)
    if args.json:
        print_json({**partial, **front.to_json()})
        return 0
    if note:
        print(note)
    from strider_jax.analysis.front import hypervolume_words

    senses = ", ".join(o.text() for o in front.objectives)
    print(f"{args.dir}: Pareto front of {len(front.designs)} designs over {senses} "
          f"({front.counts_words()}); "
          f"{hypervolume_words(front)}")
    print(format_front(front, args.n))
    if args.n is not None and len(front.designs) > args.n:
        print(f"({min(args.n, len(front.designs))} of {len(front.designs)} front designs shown, "
              "spread along the first objective; all in --json / --out)")
    from strider_jax.analysis.front import tradeoff_words

    print("trade-off: " + "; ".join(tradeoff_words(front, also=("p_valid",))))
    if front.n_unstable:
        print(f"{front.n_unstable} of {len(front.designs)} front designs end with the CG "
              "outside the final support (stability_margin <= 0): valid steps after which "
              "the tripod must still catch itself")
    if args.walk is not None:
        n_walk = int(front.designs["walks"].sum()) if len(front.designs) else 0
        print(f"walks: {n_walk} of {len(front.designs)} front designs take {args.walk} steps "
              f"along {args.walk_path!r}, {args.walk_reset} reset (steps_taken, walk_failure; "
              "docs/model.md, Walking)")
    weights = [c for c in ("w1", "w2", "w3", "w4") if c in front.designs]
    if weights and "cost" in front.designs:
        w = ", ".join(f"{c} = {float(front.designs[c].iloc[0]):g}" for c in weights)
        print(f"cost: the Table 1 weighted sum (one scalarisation; weights {w})")
    if args.out is not None:
        print(f"wrote {args.out}/front.parquet (strider crosscheck --model 3d --from {args.out})")
    return 0
