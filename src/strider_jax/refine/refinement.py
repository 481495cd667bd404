"""Refinement of the Table 1 cost: starts projected into the box, minimised, kept as designs."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import Config
from strider_jax.core.design import Design, validate_design
from strider_jax.core.failure import Failure
from strider_jax.refine.box import make_box, start_batch
from strider_jax.refine.loop import RefineSettings, Run, minimize, minimize_config
from strider_jax.refine.objective import Objective

__all__ = ["Refinement", "refine"]


@dataclass(frozen=True)
class Refinement:
    """Outcome of :func:`refine`.

    Attributes:
        run: the optimiser :class:`Run` (objective: the cost).
        start: the start designs after projection into the box (N,).
        final: the refined designs (N,): each start's best ok point (a valid step where
            the start makes one).
        projected: whether a start had to be moved into the box, (N,) bool.
        config: the (differentiable) settings used.
        settings: the optimiser settings used.
    """

    run: Run
    start: Design
    final: Design
    projected: np.ndarray
    config: Config
    settings: RefineSettings

    @property
    def best(self) -> int | None:
        """Index of the start whose final design has the lowest cost among those that make a
        valid step, else among the ok ones (valid steps first, as every ranking here)."""
        ok = np.asarray(self.run.result.failure) == int(Failure.OK)
        valid = ok & np.asarray(self.run.result.valid, bool)
        cost = np.where(valid if valid.any() else ok, np.asarray(self.run.result.cost), np.inf)
        return None if not np.any(np.isfinite(cost)) else int(np.argmin(cost))


def refine(starts: Design, names: Sequence[str],
           bounds: Mapping[str, tuple[float, float]] | None = None,
           config: Config | None = None, settings: RefineSettings | None = None,
           log: Callable[[str], None] | None = None) -> Refinement:
    """Lower the Table 1 cost of N start designs by gradients, all at once.

    Args:
        starts: start designs, batched (N,) (a single design is one start).
        names: free parameters, e.g. ``("l3", "l4", "c4", "k")``.
        bounds: ``{name: (lo, hi)}``; defaults from :func:`default_bounds` of the first start.
        config: simulation settings.
        settings: optimiser settings.
        log: progress callback (see :func:`minimize`).

    Returns:
        A :class:`Refinement`; ``final`` equals ``start`` for a start that is not ok.

    Example:
        >>> import jax; jax.config.update("jax_enable_x64", True)
        >>> from strider_jax import make_design
        >>> ref = refine(make_design(), ("l3", "l4", "c4", "k"))  # doctest: +SKIP
        >>> ref.run.value0, ref.run.value  # doctest: +SKIP
    """
    starts = start_batch(starts)
    validate_design(starts)
    box = make_box(names, bounds, starts)
    u_raw = box.to_unit(box.values(starts))
    projected = np.any((u_raw < 0.0) | (u_raw > 1.0), axis=-1)
    run = minimize(starts, Objective.cost(), box, np.clip(u_raw, 0.0, 1.0), config, settings,
                   log, keep_valid=True)
    settings = settings or RefineSettings()
    used = minimize_config(config, settings, box)
    dtype = used.dtype
    start = box.apply(starts.astype(dtype), jnp.asarray(run.u0, dtype))
    final = box.apply(starts.astype(dtype), jnp.asarray(run.u, dtype))
    return Refinement(run=run, start=start, final=final, projected=projected,
                      config=used, settings=settings)

