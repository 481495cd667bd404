"""``strider refine --method constrained``: robust refinement (:mod:`strider_jax.refine.robust`).

Starts: with ``--from DIR`` (a sweep, ``strider robust`` or ``strider refine`` output) the
``--top`` designs with the lowest ``robust_cost`` among its ``4 --top`` best; else the
``--set`` design plus ``--starts N - 1`` random box points with a valid nominal step.
Writes ``refine.parquet`` (one row per start), ``refine.json`` (settings, for
``strider crosscheck --model 3d --from``), ``convergence.parquet`` and ``convergence.png``.
"""

from __future__ import annotations

import argparse
import time
from typing import Any

from strider_jax.cli._refine import finish, print_summary, progress_log, write_outputs
from strider_jax.core.config import is_integer

__all__ = ["run_constrained"]


def _names(text: str | None) -> tuple[str, ...]:
    from strider_jax.refine.robust import ROBUST_NAMES

    if text is None:
        return ROBUST_NAMES
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    if not names:
        raise ValueError(f"--params {text!r}: name at least one design parameter")
    return names


def run_constrained(args: argparse.Namespace) -> int:
    """Run ``strider refine --method constrained`` (flags of ``strider refine``)."""
    from strider_jax.cli._common import enable_x64, settings_from_args

    enable_x64()
    import numpy as np

    from strider_jax.core.settings import design_and_config, parse_bounds
    from strider_jax.refine.files import run_fields, write_settings
    from strider_jax.refine.robust import (
        RobustSettings,
        refine_robust,
        robust_box,
        robust_convergence_frame,
        robust_refinement_summary,
        robust_refinement_table,
        starts_by_robust_cost,
    )

    t0 = time.perf_counter()
    names = _names(args.params)
    bounds = parse_bounds(args.bounds)
    flat = settings_from_args(args)
    solver = RobustSettings().solver.replace(max_evals=args.steps, tol=args.tol)
    if getattr(args, "derivatives", None):
        solver = solver.replace(derivatives=args.derivatives)
    settings = RobustSettings(samples=args.samples, seed=args.seed, cvar_alpha=args.cvar,
                              solver=solver)
    log = progress_log(args.json)
    if args.source:
        from strider_jax.crosscheck.confirm import designs_from_dir

        if args.starts != 1:
            raise ValueError("--starts is for --set starts; with --from use --top")
        if not (is_integer(args.top) and args.top >= 1):
            raise ValueError(f"--top = {args.top!r} is invalid; allowed: int >= 1")
        candidates, ids, source_config, _ = designs_from_dir(args.source, 4 * args.top)
        base, config = design_and_config({**source_config, **flat})
        robust_box(names, bounds, base)  # bad names or bounds fail before any simulation
        starts, order = starts_by_robust_cost(candidates.astype(config.dtype), args.top,
                                              config=config, settings=settings)
        design_id = np.asarray(ids)[order]
    else:
        base, config, starts = seeded_starts(flat, names, bounds, args.starts, args.seed)
        design_id = np.arange(args.starts)
    log(f"refining {len(design_id)} start(s) over {', '.join(names)}: robust cost over "
        f"{settings.samples} copies, every copy's margins as constraints")
    ref = refine_robust(starts, names, bounds, config, settings=settings, log=log)

    table = robust_refinement_table(ref, design_id)
    best = ref.best
    paths = write_outputs(args.out, table, robust_convergence_frame(ref), best,
                          title="refine (constrained, robust)")
    write_settings(args.out, config, method="constrained", params=list(names),
                   samples=settings.samples, seed=settings.seed,
                   cvar_alpha=settings.cvar_alpha, tolerances=ref.tolerances.to_dict(),
                   **run_fields(ref.box, ref.settings, args))
    summary = robust_refinement_summary(ref, table, names)
    per_start = summary.pop("per_start")
    best_record = summary.pop("best")
    summary = {**summary, **paths, "wall_s": time.perf_counter() - t0, "best": best_record,
               "per_start": per_start}
    return finish(summary, args.json, _print)


def seeded_starts(flat: dict[str, Any], names: Any, bounds: Any, n: Any,
                  seed: int) -> tuple[Any, Any, Any]:
    """``(base, config, starts)``: the ``--set`` design and ``n - 1`` random valid starts
    around it in the robust box (both refine methods' starts without ``--from``)."""
    from strider_jax.core.design import stack_designs
    from strider_jax.core.settings import design_and_config
    from strider_jax.refine.robust import random_valid_starts, robust_box

    base, config = design_and_config(flat)
    if not (is_integer(n) and n >= 1):
        raise ValueError(f"--starts = {n!r} is invalid; allowed: int >= 1")
    box = robust_box(names, bounds, base)
    singles = [base]
    if n > 1:
        extra = random_valid_starts(box, base, n - 1, seed, config)
        singles += [jax_row(extra, i) for i in range(n - 1)]
    return base, config, stack_designs(singles)


def jax_row(design: Any, i: int) -> Any:
    """Row ``i`` of a batched design."""
    import jax

    return jax.tree.map(lambda x: x[i], design)


def _print(summary: dict[str, Any]) -> None:
    def describe(best: dict[str, Any]) -> tuple[str, Any, list[str]]:
        headline = (f"best: start {best['start_id']} (design {best['design_id']}), robust cost "
                    f"{best['start_robust_cost']:.6g} -> {best['robust_cost']:.6g}, p_valid "
                    f"{best['start_p_valid']:.3g} -> {best['p_valid']:.3g}, valid "
                    f"{best['valid']}, {best['evaluations']} evaluations ({best['stop']}, kkt "
                    f"{best['kkt']:.2g})")
        margins = [f"  {name:>18s} = {m['nominal']:.4g}   (worst copy {m['min']:.4g})"
                   for name, m in best["margins"].items()]
        return headline, best["free"], margins

    print_summary(summary, f"starts: {summary['starts']} ({summary['valid_starts']} valid), "
                  f"valid after: {summary['valid']}, improved: {summary['improved']}, stops "
                  f"{summary['stops']}, wall {summary['wall_s']:.1f} s", "no finite design",
                  describe)
