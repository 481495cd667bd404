"""The box of free parameters of a refinement, its default bounds and the random starts."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.design import Design
from strider_jax.core.params import PAPER_BOX, cg_outside, param, parse_names
from strider_jax.core.params import Box as ParamBox
from strider_jax.core.settings import parse_bounds

__all__ = [
    "PAPER_BOUNDS",
    "Box",
    "default_bounds",
    "make_box",
    "parse_bounds",
    "parse_names",
    "random_starts",
    "start_batch",
]


def start_batch(starts: Design, what: str = "starts") -> Design:
    """``starts`` as a batch (N,): a single design becomes one start.

    Raises:
        ValueError: an empty batch (no start to refine from; the box is read from it).
    """
    if not starts.batch_shape:
        return jax.tree.map(lambda x: jnp.asarray(x)[None], starts)
    if len(starts.batch_shape) != 1 or starts.batch_shape[0] == 0:
        raise ValueError(f"{what} has batch shape {starts.batch_shape}; expected (N,) with "
                         "N >= 1 designs")
    return starts


PAPER_BOUNDS: dict[str, tuple[float, float]] = PAPER_BOX
"""The ranges of the paper's grid optimisation (section "Parametric Study") [m]."""

_ABSOLUTE_BOUNDS: dict[str, tuple[float, float]] = {
    "inertia_scale": (0.1, 10.0),
    "phi0": (-0.5, 0.5),
    "shank_angle0_deg": (-30.0, 30.0),
    "b_knee": (0.0, 1.0),
}


class Box(ParamBox):
    """A box of free parameters: a :class:`strider_jax.core.params.Box` on a linear scale
    whose names are not cost weights (they define the objective).

    Attributes:
        names: flat parameter names, (P,).
        low: lower bounds, (P,) [unit of each parameter].
        high: upper bounds, (P,).
    """

    def __post_init__(self) -> None:
        for name, lo, hi in zip(self.names, self.low, self.high, strict=False):
            _check_bound(name, float(lo), float(hi))
        if any(self.log):
            raise ValueError("a refinement box is linear: log must be False for every name")
        super().__post_init__()


def _check_bound(name: str, lo: float, hi: float) -> None:
    spec = param(name)
    if spec.field == "cost_weights":
        raise ValueError(f"{name} is a cost weight: it defines the objective and cannot be free")
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"bounds of {name} = {lo!r}:{hi!r} are invalid: need finite LO < HI")
    if spec.leaves(lo, hi):
        raise ValueError(f"bounds of {name} = {lo:g}:{hi:g} leave its allowed range "
                         f"{spec.range_text()}")


def default_bounds(name: str, base: Design) -> tuple[float, float]:
    """The default box of one parameter around a single base design.

    ``l3``, ``l4``, ``c4``: the paper's optimisation ranges (:data:`PAPER_BOUNDS`).
    ``I_i``: ``[0.01 b, b]`` with the physical bound ``b = m_i c_i (l_i - c_i)`` (the
    largest inertia about the CG of a mass on ``[0, l_i]`` with its CG at ``c_i``).
    ``inertia_scale`` [0.1, 10], ``phi0`` +-0.5 rad, ``shank_angle0_deg`` +-30 deg,
    ``b_knee`` [0, 1] N m s/rad. Anything else: +-50 % of the base value.
    """
    if name in PAPER_BOUNDS:
        return PAPER_BOUNDS[name]
    if name in _ABSOLUTE_BOUNDS:
        return _ABSOLUTE_BOUNDS[name]
    spec = param(name)
    if spec.field == "inertia":
        i = spec.index
        m, c, length = (float(np.asarray(x)[i]) for x in (base.mass, base.cg, base.length))
        bound = m * c * (length - c)
        if not bound > 0.0:
            raise ValueError(f"no default bounds for {name}: m{i + 1} c{i + 1} (l{i + 1} - "
                             f"c{i + 1}) = {bound:g} kg m^2; give --bounds {name}=LO:HI")
        return 0.01 * bound, bound
    value = float(np.asarray(base.get(name)))
    if not math.isfinite(value) or value == 0.0:
        raise ValueError(f"no default bounds for {name} = {value:g}; give --bounds {name}=LO:HI")
    lo, hi = sorted((0.5 * value, 1.5 * value))
    return max(lo, spec.low) if not spec.low_open else lo, min(hi, spec.high)


def make_box(names: Sequence[str], bounds: Mapping[str, tuple[float, float]] | None = None,
             base: Design | None = None) -> Box:
    """A :class:`Box` of ``names``: ``bounds`` where given, else :func:`default_bounds`.

    Args:
        names: free parameters.
        bounds: ``{name: (lo, hi)}`` overrides; a name not free is an error.
        base: single design the relative defaults refer to (default: the paper's).

    Raises:
        ValueError: an unknown or repeated name, bounds for a parameter that is not free,
            ``lo >= hi``, or bounds outside the parameter's allowed range.
    """
    from strider_jax.core.design import default_design

    names = tuple(names)
    bounds = dict(bounds or {})
    extra = sorted(set(bounds) - set(names))
    if extra:
        raise ValueError(f"--bounds given for {', '.join(extra)}, which are not free "
                         f"(free: {', '.join(names)})")
    base = default_design() if base is None else base
    if base.batch_shape:
        base = jax.tree.map(lambda x: x[0], base)
    pairs = [bounds[n] if n in bounds else default_bounds(n, base) for n in names]
    return Box(names, tuple(p[0] for p in pairs), tuple(p[1] for p in pairs))


def random_starts(box: Box, base: Design, n: int, seed: int) -> list[Design]:
    """``n`` uniform random points of the box put into ``base``, each with ``c_i <= l_i``.

    Drawn with ``numpy.random.default_rng(seed)`` and rejected where a CG leaves its link
    (:func:`strider_jax.core.params.cg_outside`).

    Raises:
        ValueError: the box holds (almost) no such point.
    """
    import jax.numpy as jnp

    rng = np.random.default_rng(seed)
    out: list[Design] = []
    for _ in range(100):
        if len(out) >= n:
            break
        for row in rng.uniform(size=(max(n, 16), box.size)):
            design = box.apply(base, jnp.asarray(row, base.length.dtype))
            if len(out) < n and not np.any(cg_outside(design.cg, design.length)):
                out.append(design)
    if len(out) < n:
        raise ValueError("the box holds almost no design with every CG inside its link "
                         "(c_i <= l_i): narrow --bounds")
    return out
