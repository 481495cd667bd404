"""``strider simulate``: one step of one design, as a table, JSON, a figure or a GIF."""

from __future__ import annotations

import argparse
from typing import Any

from strider_jax.cli._common import (
    add_design_arguments,
    add_output,
    enable_x64,
    print_json,
    settings_from_args,
)

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> None:
    """Register the ``simulate`` subcommand."""
    parser = subparsers.add_parser(
        "simulate", help="simulate one step of one design",
        description="Simulate one STriDER step (Table 2 defaults unless --set/--design).",
    )
    add_design_arguments(parser)
    parser.add_argument("--engine", choices=("jax", "reference"), default="jax",
                        help="JAX model (default) or the independent SciPy reference")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_output(parser, "--plot", metavar="FILE.png", companions=("{stem}_contact{suffix}",),
               help="stick-figure strobe every 0.1 s beside angles and foot height; "
               "with contact=liftoff also FILE_contact.png, the ground forces")
    add_output(parser, "--animate", metavar="FILE.gif", help="GIF animation of the step")
    parser.set_defaults(run=run)


def _jax_run(settings: dict[str, Any], need_trajectory: bool) -> tuple[dict[str, Any], Any]:
    from strider_jax.core.failure import Failure
    from strider_jax.core.settings import design_and_config
    from strider_jax.physics.simulate import simulate

    design, config = design_and_config(settings, save_trajectory=need_trajectory)
    solution = simulate(design, config)
    values = {name: bool(v) if name == "valid" else float(v)
              for name, v in solution.result.to_dict().items() if name != "failure"}
    failure = Failure(int(solution.result.failure))
    values.update(failure=failure.label, message=failure.message, engine="jax",
                  time_loop=_time_loop(config), verdict=verdict(values),
                  precision=config.precision.value, dt=config.dt,
                  contact=config.contact.value)
    return values, (design, solution)


def _time_loop(config: Any) -> str:
    """The JAX engine's time loop that ran one design: ``xla``, ``fused`` or ``kernel``
    (``auto`` picks xla for one design; a kernel that cannot compile falls back to xla)."""
    from strider_jax.core.config import Engine
    from strider_jax.engines.kernel import kernel_available

    loop = config.resolved_engine(batch=1)
    if loop is Engine.KERNEL and not kernel_available(config):
        loop = Engine.XLA
    return loop.value


def verdict(values: dict[str, Any]) -> str:
    """``"a valid step"``, or ``"not a valid step: margin_upright = -44.2, ..."``: the
    margins that are not > 0 (docs/model.md, Valid step), from the metrics ``values``."""
    from strider_jax.core.names import MARGIN_NAMES

    low = [f"{name} = {values[name]:.4g}" for name in MARGIN_NAMES
           if name in values and not values[name] > 0.0]
    return "a valid step" if not low else "not a valid step: " + ", ".join(low)


def _reference_run(settings: dict[str, Any]) -> dict[str, Any]:
    from strider_jax.core.settings import split_settings
    from strider_jax.reference import simulate_reference

    design, config = split_settings(settings)
    if config.get("precision", "f64") != "f64" or config.get("control_hold") == "zoh":
        raise ValueError("the reference engine runs in f64 with continuous control only")
    if "dt" in config:
        raise ValueError("the reference engine is adaptive (DOP853): dt does not apply")
    from strider_jax.core.config import Config

    # the reference's own default contact is lenient; the CLI's is Config's (liftoff)
    params = {**design, "contact": Config().contact.value,
              **{k: v for k, v in config.items() if k in ("contact", "t_max")}}
    ref = simulate_reference(params)
    values = dict(ref.metrics)
    from strider_jax.tables.masks import MARGIN_NAMES, valid_from_margins

    margins = {name: [values[name]] for name in MARGIN_NAMES}
    values.update(valid=bool(valid_from_margins(margins)[0]),
                  failure=ref.failure, verdict=verdict(values), engine="reference",
                  precision="f64", contact=params["contact"])
    return values


def run(args: argparse.Namespace) -> int:
    """Run the subcommand."""
    from strider_jax.core.settings import check_settings

    settings = settings_from_args(args)
    check_settings(settings)  # bad input is answered before JAX loads
    enable_x64()
    wants_figures = bool(args.plot or args.animate)
    if args.engine == "reference":
        if wants_figures:
            raise ValueError("--plot/--animate need --engine jax")
        values = _reference_run(settings)
    else:
        values, (design, solution) = _jax_run(settings, wants_figures)
        if wants_figures:
            from strider_jax.plots.step import step_animation, step_figure
            from strider_jax.tables.kinematics import step_frames

            frames = step_frames(design, solution)
            if args.plot:
                step_figure(frames).savefig(args.plot, dpi=120)
                if values.get("contact") == "liftoff":
                    from pathlib import Path

                    from strider_jax.plots.contact import contact_force_figure

                    path = Path(args.plot)
                    contact_path = path.with_name(f"{path.stem}_contact{path.suffix}")
                    contact_force_figure(frames).savefig(contact_path, dpi=120)
            if args.animate:
                step_animation(frames, args.animate)
    if args.json:
        print_json(values)
    else:
        width = max(map(len, values))
        for name, value in values.items():
            text = f"{value:.6g}" if isinstance(value, float) else str(value)
            print(f"{name:<{width}}  {text}")
    return 0
