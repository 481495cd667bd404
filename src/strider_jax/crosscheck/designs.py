"""Design sets for the cross-checks: the paper's (l3, l4, c4) box and random perturbations.

Host-only; returns batched :class:`~strider_jax.Design` objects built with
:func:`~strider_jax.design_from_columns`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from strider_jax.core.config import is_integer
from strider_jax.core.design import (
    Design,
    default_design,
    design_from_columns,
    stack_designs,
    validate_design,
)
from strider_jax.core.params import PAPER_BOX

__all__ = ["PAPER_BOX", "SAMPLES", "crosscheck_designs", "paper_box_designs", "perturbed_designs"]


SAMPLES: tuple[str, ...] = ("perturb", "random", "grid")
"""Kinds of extra designs of :func:`crosscheck_designs`."""

_PERTURB = ("l2", "l3", "l4", "c2", "c3", "c4", "m1", "m2", "m3", "m4", "k", "kp", "kd")


def _check_count(n: Any, where: str) -> None:
    if not (is_integer(n) and n >= 1):
        raise ValueError(f"{where} = {n!r} is invalid; allowed: int >= 1")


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
    _check_count(n, "n")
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
    _check_count(n, "n")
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


def crosscheck_designs(base: Design, n: int, sample: str | None = None, model: str = "planar",
                       seed: int = 0, dtype: Any = None) -> Design:
    """The design set of a cross-check: ``base``, then ``n - 1`` more, batched.

    Args:
        base: the first design (single).
        n: number of designs (``grid``: ``round(n^(1/3))^3`` designs, ``base`` not among them).
        sample: ``perturb`` (:func:`perturbed_designs`), ``random`` or ``grid``
            (:func:`paper_box_designs`); default ``perturb`` for the planar model, else
            ``random``.
        model: ``planar`` or ``3d`` (chooses the default ``sample``).
        seed: seed of the extra designs.
        dtype: floating dtype of the extra designs.

    Raises:
        ValueError: ``n < 1`` or an unknown ``sample``.
    """
    import jax

    _check_count(n, "--n")
    sample = sample or ("perturb" if model == "planar" else "random")
    if sample not in SAMPLES:
        raise ValueError(f"sample = {sample!r} is invalid; allowed: {'|'.join(SAMPLES)}")
    if n == 1:
        return stack_designs([base])
    if sample == "grid":
        return paper_box_designs(n, sample="grid", base=base, dtype=dtype)
    if sample == "random":
        extra = paper_box_designs(n - 1, seed=seed, base=base, dtype=dtype)
    else:
        extra = perturbed_designs(n - 1, seed=seed, base=base, dtype=dtype)
    singles = [base] + [jax.tree.map(lambda x, i=i: x[i], extra) for i in range(n - 1)]
    return stack_designs(singles)
