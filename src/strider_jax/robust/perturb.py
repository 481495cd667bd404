"""Perturbed copies of designs drawn from their :class:`~strider_jax.robust.tolerances.Tolerances`.

A :class:`Tolerances` says how far a built robot may differ from its design. Every
perturbation is **uniform** over its band: a tolerance is quoted as a bound (a part outside
``+-2 mm`` is out of spec and rejected), and the uniform law is the least-informative law
on a bounded interval; a normal law would need a standard deviation nobody quoted and its
tails would cross the bounds that keep a design physical (lengths and masses > 0, the CG
on its link). The ground friction is uniform over the range of floors the robot should
walk on, for the same reason.

Perturbations use **common random numbers**: :func:`unit_draws` fixes one set of ``S``
unit draws from a seed, and :func:`perturb` scales the same draws to every design, so two
neighbouring designs see the same ``S`` perturbed robots and a difference in their
robustness is the designs', not the sampler's. Copy ``s`` of design ``n``::

    l_i    = l_i + dl u_l[s, i]                   (clipped to >= 1e-4 m)
    c_i    = clip(c_i + dc u_c[s, i], 0, l_i)     (the CG stays on its (perturbed) link)
    m_i    = m_i (1 + dm u_m[s, i])               (dm < 1: masses stay > 0)
    I_i    = I_i(m, l) (1 + dI u_I[s, i])         (rod formula or given inertia, dI < 1)
    k      = k (1 + dk u_k[s])
    theta0 = shank_angle0_deg + dtheta u_t[s]     (clipped to [-90, 90] deg)
    phi0   = phi0 + dphi u_p[s]                   (clipped to [-pi, pi] rad)
    mu     = mu_low + (mu_high - mu_low) v[s]

with ``u ~ U[-1, 1]`` and ``v ~ U[0, 1]``. Everything is ``jnp`` and traceable: the copies
are differentiable in the design (and, through :mod:`strider_jax.robust.objective`, so is
the robust cost).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import check_count, is_integer
from strider_jax.core.design import Design
from strider_jax.core.params import rod_inertia
from strider_jax.robust.tolerances import Tolerances

__all__ = ["UnitDraws", "unit_draws", "perturb", "check_samples"]


_MIN_LENGTH = 1e-4
"""Smallest perturbed link length [m] (a 2 mm tolerance never reaches it on a real link)."""


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class UnitDraws:
    """``S`` fixed unit draws, scaled to any design by :func:`perturb`.

    Attributes:
        length: ``u_l``, (S, 4) in [-1, 1].
        cg: ``u_c``, (S, 4) in [-1, 1].
        mass: ``u_m``, (S, 4) in [-1, 1].
        inertia: ``u_I``, (S, 4) in [-1, 1].
        k: ``u_k``, (S,) in [-1, 1].
        shank_angle0: ``u_t``, (S,) in [-1, 1].
        phi0: ``u_p``, (S,) in [-1, 1].
        mu: ``v``, (S,) in [0, 1].
    """

    length: jax.Array
    cg: jax.Array
    mass: jax.Array
    inertia: jax.Array
    k: jax.Array
    shank_angle0: jax.Array
    phi0: jax.Array
    mu: jax.Array

    @property
    def samples(self) -> int:
        """Number of copies ``S``."""
        return int(np.shape(self.k)[-1])

    def take(self, index: Any) -> UnitDraws:
        """The draws of the copies ``index`` (an int, slice or index array).

        Raises:
            ValueError: an index outside ``[-S, S)`` (JAX would read the last copy).
        """
        if not isinstance(index, jax.core.Tracer | slice):  # a slice never goes past the end
            try:
                np.arange(self.samples)[np.asarray(index)]
            except IndexError:
                raise ValueError(f"copy index {index!r} is out of range; allowed: -{self.samples}"
                                 f" .. {self.samples - 1} ({self.samples} copies)") from None
        return jax.tree.map(lambda x: x[index], self)


def check_samples(samples: Any) -> int:
    """``samples`` as an int >= 1.

    Raises:
        ValueError: not an integer, or < 1 (names ``samples``).
    """
    return check_count(samples, "samples")


def unit_draws(samples: int, seed: int = 0, dtype: Any = None) -> UnitDraws:
    """One fixed set of ``samples`` unit draws (common random numbers), host-generated.

    NumPy's PCG64 with ``seed`` makes the draws identical on every platform and device.

    Args:
        samples: copies ``S``, >= 1.
        seed: integer seed.
        dtype: floating dtype (default: JAX's default float).

    Raises:
        ValueError: ``samples < 1`` or a non-integer seed.
    """
    samples = check_samples(samples)
    if not is_integer(seed):
        raise ValueError(f"seed = {seed!r} is invalid; allowed: an integer")
    rng = np.random.default_rng(int(seed))
    dtype = dtype or jnp.result_type(float)
    sym = lambda *shape: jnp.asarray(rng.uniform(-1.0, 1.0, shape), dtype)  # noqa: E731
    return UnitDraws(length=sym(samples, 4), cg=sym(samples, 4), mass=sym(samples, 4),
                     inertia=sym(samples, 4), k=sym(samples), shank_angle0=sym(samples),
                     phi0=sym(samples),
                     mu=jnp.asarray(rng.uniform(0.0, 1.0, samples), dtype))


def perturb(design: Design, tolerances: Tolerances, draws: UnitDraws) -> Design:
    """Perturbed copies of a design: batch shape ``design.batch_shape + (S,)``.

    Args:
        design: one design or a batch ``(N,)``.
        tolerances: the bands.
        draws: the unit draws (the same for every design).

    Returns:
        A Design with fields ``(..., S, ...)``; the inertias are given explicitly
        (``inertia_given`` True), perturbed from the copy's own rod formula or given value.
    """
    t = tolerances
    lead = design.batch_shape
    dtype = jnp.result_type(design.length)
    d = jax.tree.map(lambda u: jnp.asarray(u, dtype), draws)

    def each(x: jax.Array, tail: int) -> jax.Array:
        """Insert the copy axis before the last ``tail`` axes of a design field."""
        x = jnp.asarray(x)
        return jnp.expand_dims(x, axis=x.ndim - tail)

    length = jnp.maximum(each(design.length, 1) + t.length * d.length, _MIN_LENGTH)
    cg = jnp.clip(each(design.cg, 1) + t.cg * d.cg, 0.0, length)
    mass = each(design.mass, 1) * (1.0 + t.mass * d.mass)
    rod = rod_inertia(mass, length, each(design.inertia_scale, 0)[..., None])
    base_inertia = jnp.where(each(design.inertia_given, 1), each(design.inertia, 1), rod)
    inertia = base_inertia * (1.0 + t.inertia * d.inertia)
    shank = jnp.clip(each(design.shank_angle0_deg, 0) + t.shank_angle0_deg * d.shank_angle0,
                     -90.0, 90.0)
    phi0 = jnp.clip(each(design.phi0, 0) + jnp.deg2rad(t.phi0_deg) * d.phi0, -jnp.pi, jnp.pi)
    mu = t.mu_low + (t.mu_high - t.mu_low) * d.mu
    shape = (*lead, draws.samples)
    changed = {"length": length, "cg": cg, "mass": mass, "inertia": inertia,
               "inertia_given": jnp.ones((*shape, 4), dtype=bool),
               "k": each(design.k, 0) * (1.0 + t.k * d.k), "shank_angle0_deg": shank,
               "phi0": phi0, "mu": jnp.broadcast_to(mu, shape)}
    out = {}
    for f in dataclasses.fields(Design):
        if f.name in changed:
            out[f.name] = jnp.broadcast_to(changed[f.name],
                                           (*shape, *np.shape(getattr(design, f.name))[len(lead):]))
        else:
            x = getattr(design, f.name)
            tail = np.ndim(x) - len(lead)
            out[f.name] = jnp.broadcast_to(each(x, tail), (*shape, *np.shape(x)[len(lead):]))
    return Design(**out)
