"""The public entry point: simulate one step for one design or a batch of designs.

:func:`simulate` validates on the host, casts to the configured precision and calls one
jitted function (``config`` static), ``vmap``-ped over any leading batch axes, or, where
``Config.engine`` resolves to ``fused``, the forward lane-refill engine
(:mod:`strider_jax.engines.fused`), or to ``kernel``, the native kernel engine
(:mod:`strider_jax.engines.kernel`; where it cannot compile, the XLA engine with one
warning).
:func:`simulate_step` is the pure single-design function for the user's own
``jit``/``vmap``/``grad``.
"""

from __future__ import annotations

import math
import warnings
from functools import partial

import jax

from strider_jax.core.config import Config, Engine
from strider_jax.core.design import Design, is_traced, validate_design
from strider_jax.core.types import Solution
from strider_jax.engines.fused import simulate_fused
from strider_jax.engines.kernel import KernelUnavailable, simulate_kernel
from strider_jax.physics.integrate import integrate
from strider_jax.physics.metrics import step_result

__all__ = ["Solution", "simulate", "simulate_step"]


def simulate_step(design: Design, config: Config) -> Solution:
    """Simulate one design (no batch axis).

    Pure and traceable: it does no validation (for jit/vmap/grad); an invalid design gives
    a failure code and the penalty cost, not an error. Check a design with
    :func:`~strider_jax.core.design.validate_design`, or call :func:`simulate`, which validates
    on the host before compiling.

    Args:
        design: a single :class:`Design`, cast to ``config.dtype`` (a design of the other
            precision would mix the two).
        config: static settings.

    Returns:
        A :class:`Solution` for that design.

    Raises:
        ValueError: ``f64`` without ``jax_enable_x64`` (JAX would run it in fp32).
    """
    config.check_runtime()
    design = design.astype(config.dtype)
    start, final, trajectory = integrate(design, config)
    return Solution(result=step_result(design, start, final, config), trajectory=trajectory)


@partial(jax.jit, static_argnames="config")
def _simulate_jit(design: Design, config: Config) -> Solution:
    fn = partial(simulate_step, config=config)
    for _ in design.batch_shape:
        fn = jax.vmap(fn)
    return fn(design)


def simulate(design: Design, config: Config | None = None, validate: bool = True) -> Solution:
    """Simulate one step for a design or a batch of designs.

    Args:
        design: a :class:`Design`, optionally with leading batch axes ``(B,)``.
        config: static settings (default :class:`Config`).
        validate: check the design on the host first; False for a caller whose designs
            may leave the ranges on purpose (an optimiser's trials, whose failures are
            results: codes and margins, as under ``jit``).

    Returns:
        A :class:`Solution` whose fields carry the design's batch axes.

    Raises:
        ValueError: an invalid parameter (named), or ``f64`` without ``jax_enable_x64``.
            Checked before anything compiles; traced designs are not checked.

    Example:
        >>> import jax; jax.config.update("jax_enable_x64", True)
        >>> from strider_jax import make_design, simulate
        >>> sol = simulate(make_design(l3=0.6))
        >>> float(sol.result.step_time)  # doctest: +SKIP
    """
    config = config or Config()
    config.check_runtime()
    if validate:
        validate_design(design)
    engine = config.resolved_engine(batch=math.prod(design.batch_shape))
    if is_traced(design):  # under the user's jit, vmap or grad: no host loop
        if config.engine is Engine.KERNEL:
            raise ValueError("engine = 'kernel' runs host arrays: it cannot run under jit, "
                             "vmap or grad; use engine = 'xla' (or 'auto', which picks it "
                             "there)")
        engine = Engine.XLA if engine is Engine.KERNEL else engine
    if engine is Engine.KERNEL:
        try:
            return Solution(simulate_kernel(design.astype(config.dtype), config),
                            trajectory=None)
        except KernelUnavailable as error:
            _warn_fallback(error)
            config = config.replace(engine=Engine.XLA)
    if engine is Engine.FUSED and math.prod(design.batch_shape) > 0:  # XLA: an empty batch
        return Solution(simulate_fused(design.astype(config.dtype), config), trajectory=None)
    return _simulate_jit(design.astype(config.dtype), config)


_WARNED: set[str] = set()


def _warn_fallback(error: KernelUnavailable) -> None:
    """One warning line per distinct reason and process: the kernel engine fell back."""
    message = f"{error}; falling back to engine = 'xla'"
    if message not in _WARNED:
        _WARNED.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)
