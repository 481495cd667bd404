"""``strider sweep SPEC.toml --out DIR``: run or resume a design sweep."""

from __future__ import annotations

import argparse
import sys

from strider_jax.cli._common import add_output

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``strider sweep``."""
    parser = subparsers.add_parser(
        "sweep", help="run or resume a design sweep from a TOML spec",
        description="Run the designs of a spec file in chunks on every local device, writing "
        "one Parquet file per chunk into DIR. Rerunning on an interrupted or damaged DIR "
        "computes only the missing and damaged chunks (each is checked against its "
        "recorded SHA-256); DIR is locked while a sweep writes into it.",
    )
    parser.add_argument("spec", metavar="SPEC.toml", help="sweep spec file (see sweeps/)")
    add_output(parser, "--out", required=True, metavar="DIR", claimed=False, force=False,
               help="results directory")
    parser.add_argument("--precision", choices=("f32", "f64"),
                        help="override the spec's precision")
    parser.add_argument("--chunk", type=int, metavar="N",
                        help="designs per chunk for a new DIR (default: spec, else automatic)")
    parser.add_argument("--devices", type=int, metavar="N",
                        help="use the first N local devices (default: all)")
    parser.add_argument("--force-new", action="store_true",
                        help="discard DIR's results and start over (needed when DIR holds "
                        "another spec's results)")
    parser.add_argument("--plan-only", action="store_true",
                        help="say the plan's size (designs, chunks, bytes of results) and its "
                        "expected time, timed on one compiled batch of its own designs, then "
                        "stop: nothing is written (a large plan says both before its first "
                        "chunk anyway)")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary text")
    group = parser.add_argument_group(
        "several processes / hosts",
        "with --distributed every process runs the same command on a shared DIR and computes "
        "its share of the missing chunks; SLURM and Open MPI are detected, otherwise give all "
        "of --coordinator, --num-processes and --process-id",
    )
    group.add_argument("--distributed", action="store_true",
                       help="join a multi-process run (jax.distributed.initialize)")
    group.add_argument("--coordinator", metavar="HOST:PORT", help="address of process 0")
    group.add_argument("--num-processes", type=int, metavar="N", help="number of processes")
    group.add_argument("--process-id", type=int, metavar="I", help="this process's id")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Run the sweep (or only plan it); exit 0 when this run finished its share (or its
    plan), 130 when interrupted, 1 when a chunk could not be written."""
    from strider_jax.cli._common import enable_x64, print_json
    from strider_jax.sweep.spec import load_spec

    explicit = (args.coordinator, args.num_processes, args.process_id)
    if not args.distributed and any(v is not None for v in explicit):
        raise ValueError("--coordinator, --num-processes and --process-id need --distributed")
    if args.chunk is not None and args.chunk < 1:
        raise ValueError(f"--chunk = {args.chunk} is invalid; allowed: integer >= 1")
    if args.devices is not None and args.devices < 1:
        raise ValueError(f"--devices = {args.devices} is invalid; allowed: integer >= 1")
    spec = load_spec(args.spec)  # a missing or bad spec is answered before JAX loads
    spec.config(args.precision)
    enable_x64()
    if args.distributed:
        from strider_jax.sweep.distributed import initialize

        initialize(args.coordinator, args.num_processes, args.process_id)
    from strider_jax.sweep import run_sweep

    try:
        summary = run_sweep(spec, args.out, precision=args.precision, chunk=args.chunk,
                            devices=args.devices, quiet=args.quiet or args.json,
                            force_new=args.force_new, plan_only=args.plan_only)
    except OSError as err:  # a full or failing disk: the finished chunks are kept
        print(f"strider: error: {err}", file=sys.stderr)
        return 1
    if args.json:
        print_json(summary.to_dict())
    elif not args.quiet:
        print(summary.format())
    if not (summary.interrupted or summary.plan_only):
        _walk_after(args)
    return 130 if summary.interrupted else 0


def _walk_after(args: argparse.Namespace) -> None:
    """The spec's ``[walk]`` table: walk the best designs, write ``walk.parquet``."""
    from pathlib import Path

    import jax

    from strider_jax.sweep import load_spec

    spec = load_spec(args.spec)
    if spec.walk is None or jax.process_index() != 0:
        return
    from strider_jax.crosscheck.walk import walk_table

    w = spec.walk
    table = walk_table(args.out, top=w.top, steps=w.steps, path=w.path, with_map=w.map)
    table.to_parquet(Path(args.out) / "walk.parquet", index=False)
    if not (args.quiet or args.json):
        taken = int((table["steps_taken"] >= w.steps).sum())
        print(f"walk: {taken} of {len(table)} designs walk {w.steps} steps ({w.path}); "
              f"wrote {Path(args.out) / 'walk.parquet'}")
