"""``strider info DIR``: what a results directory holds and how far its sweep got."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``strider info``."""
    parser = subparsers.add_parser(
        "info", help="describe a sweep results directory",
        description="Spec, versions, devices, progress, counts per failure code and the runs "
        "of a results directory.",
    )
    parser.add_argument("dir", metavar="DIR", help="results directory of strider sweep")
    parser.add_argument("--json", action="store_true", help="print as JSON")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Print the description."""
    from strider_jax.cli._common import print_json
    from strider_jax.sweep import failure_counts, load_manifest
    from strider_jax.sweep.results import runs
    from strider_jax.sweep.store import verify_trajectories

    manifest = load_manifest(args.dir)
    counts = failure_counts(args.dir)
    bad = verify_trajectories(args.dir, manifest)
    if bad:
        raise ValueError(f"{args.dir!r}: damaged trajectory file(s): " + "; ".join(
            f"trajectories/{k} {v}" for k, v in bad.items()) + f". Run `strider sweep SPEC "
            f"--out {args.dir}` again with the sweep's spec to recompute them")
    records = runs(args.dir)
    state = "complete" if counts["chunks"] == manifest["n_chunks"] else "incomplete"
    if args.json:
        print_json({"dir": args.dir, "state": state, "manifest": manifest, "counts": counts,
                    "runs": records})
        return 0
    created = manifest.get("created_on", {})
    versions = manifest.get("versions", {})
    print(f"{manifest['name']}: {manifest.get('description', '')}".rstrip(": "))
    print(f"  dir        {args.dir} ({state}: {counts['chunks']}/{manifest['n_chunks']} chunks)")
    print(f"  designs    {manifest['n_designs']} in chunks of {manifest['chunk']}; axes "
          f"{', '.join(manifest['axes'])}")
    cfg = manifest.get("config", {})
    ran = ", ".join(manifest.get("engines") or []) or "-"
    print(f"  settings   precision {manifest['precision']}, dt {cfg.get('dt')} s, t_max "
          f"{cfg.get('t_max')} s, contact {cfg.get('contact')}, control {cfg.get('control_hold')}"
          f", engine {cfg.get('engine')} (ran: {ran})")
    print(f"  spec hash  {manifest['spec_hash'][:16]} (source {manifest.get('source')})")
    print(f"  created    {manifest.get('created')} on {created.get('host')} "
          f"({created.get('platform')}, {len(created.get('devices', []))} device(s), "
          f"{created.get('device_kind')}); finished {manifest.get('finished') or '-'}")
    shown = {k: v for k, v in versions.items() if k != "strider_jax_dirty"}
    if versions.get("strider_jax_dirty") and shown.get("strider_jax_commit"):
        shown["strider_jax_commit"] = f"{shown['strider_jax_commit']} (modified)"
    print("  versions   " + ", ".join(f"{k} {v}" for k, v in shown.items()))
    print(f"  rows       {counts['rows']}" + (f", {counts['invalid']} left out as invalid ("
          + ", ".join(f"{k}: {v}" for k, v in counts["invalid_by"].items()) + ")"
          if counts["invalid"] else ""))
    print(f"  steps      {counts['valid']} valid of {counts['failures'].get('ok', 0)} ok of "
          f"{counts['rows']} (valid: every margin_* > 0, docs/model.md)")
    print("  failures   " + (", ".join(f"{k} {v}" for k, v in counts["failures"].items() if v)
                             or "-"))
    for r in records:
        who = f"p{r.get('process_index')}/{r.get('process_count')}"
        print(f"  run        {r.get('started')} {who} on {r.get('host')}: "
              f"{r.get('designs_computed')} designs in {r.get('elapsed_s', 0):.1f} s "
              f"({r.get('designs_per_s', 0):.1f}/s, {len(r.get('devices', []))} x "
              f"{r.get('device_kind')}){' interrupted' if r.get('interrupted') else ''}")
    return 0
