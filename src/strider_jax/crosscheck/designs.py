"""Design sets for the cross-checks: the paper's (l3, l4, c4) box and random perturbations.

Host-only; returns batched :class:`~strider_jax.Design` objects built with
:func:`~strider_jax.design_from_columns`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from strider_jax.design import Design, default_design, design_from_columns, validate_design

__all__ = ["PAPER_BOX", "paper_box_designs", "perturbed_designs"]

PAPER_BOX: dict[str, tuple[float, float]] = {
    "l3": (0.5, 1.5),
    "l4": (0.5, 1.5),
    "c4": (0.0, 0.75),
}
"""Ranges [m] of the paper's three optimised parameters (its parametric study)."""

_PERTURB = ("l2", "l3", "l4", "c2", "c3", "c4", "m1", "m2", "m3", "m4", "k", "kp", "kd")


def paper_box_designs(n: int, seed: int = 0, sample: str = "random",
                      base: Design | None = None, dtype: Any = None) -> Design:
    """Designs over the paper's (l3, l4, c4) box, other parameters from ``base``.

    Args:
        n: number of designs (``grid``: points per axis ``k = round(n^(1/3))``, so
            ``k^3`` designs are returned).
        seed: seed of the random sample.
        sample: ``random`` (uniform) or ``grid`` (full factorial, ends included).
        base: single design for every other parameter (default: the paper's).
        dtype: floating dtype of the result.

    Returns:
        A batched design; ``c4`` is clipped to ``[0, l4]``.

    Raises:
        ValueError: ``n < 1`` or an unknown ``sample``.
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n = {n!r} is invalid; allowed: int >= 1")
    if sample == "random":
        rng = np.random.default_rng(seed)
        cols = {k: rng.uniform(lo, hi, n) for k, (lo, hi) in PAPER_BOX.items()}
    elif sample == "grid":
        k = max(1, round(n ** (1.0 / 3.0)))
        axes = [np.linspace(lo, hi, k) for lo, hi in PAPER_BOX.values()]
        mesh = np.meshgrid(*axes, indexing="ij")
        cols = {name: m.ravel() for name, m in zip(PAPER_BOX, mesh, strict=True)}
        n = k**3
    else:
        raise ValueError(f"sample = {sample!r} is invalid; allowed: random|grid")
    cols["c4"] = np.minimum(cols["c4"], cols["l4"])
    design = design_from_columns(cols, n, base=base, dtype=dtype)
    validate_design(design)
    return design


def perturbed_designs(n: int, seed: int = 0, spread: float = 0.2,
                      base: Design | None = None, dtype: Any = None) -> Design:
    """``n`` designs with lengths, CGs, masses and gains scaled by ``U(1-s, 1+s)``.

    The shank length is only lengthened, ``U(1, 1+s)``: a shorter shank soon leaves no
    release pose with the foot on the ground (``infeasible_start``). The stance link
    (``l1``, ``c1``) and the start rule stay at ``base``; each ``c_i`` is kept inside its
    link. Used to test agreement away from the nominal design.

    Raises:
        ValueError: ``n < 1`` or ``spread`` not in [0, 0.9].
    """
    if not (isinstance(n, int) and n >= 1):
        raise ValueError(f"n = {n!r} is invalid; allowed: int >= 1")
    if not 0.0 <= spread <= 0.9:
        raise ValueError(f"spread = {spread!r} is invalid; allowed range [0, 0.9]")
    base = base if base is not None else default_design(dtype)
    rng = np.random.default_rng(seed)
    cols = {name: float(np.asarray(base.get(name)))
            * rng.uniform(1.0 if name == "l4" else 1.0 - spread, 1.0 + spread, n)
            for name in _PERTURB}
    for i in (2, 3, 4):
        cols[f"c{i}"] = np.minimum(cols[f"c{i}"], cols[f"l{i}"])
    design = design_from_columns(cols, n, base=base, dtype=dtype)
    validate_design(design)
    return design
