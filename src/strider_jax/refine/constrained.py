"""Inequality-constrained minimisation over the unit box, many starts at once.

**Problem.** For each start, independently,

$$\\min_{u \\in [0, 1]^P} f(u) \\quad \\text{s.t.} \\quad c_j(u) \\ge 0,\\ j = 1..M,$$

with ``f`` and ``c`` smooth almost everywhere and the constraints scaled to O(1) by the
caller. The box is kept by projection ``clip(., 0, 1)``; the constraints by an
**augmented Lagrangian** in the Powell-Hestenes-Rockafellar (PHR) form for inequalities
(Birgin & Martinez, *Practical Augmented Lagrangian Methods*, 2014, eq. 4.3):

$$L_\\rho(u, \\lambda) = f(u) + \\frac{1}{2\\rho} \\sum_j
  \\left[\\max(0, \\lambda_j - \\rho c_j(u))^2 - \\lambda_j^2\\right],$$

$$\\nabla_u L_\\rho = \\nabla f - \\sum_j \\mu_j \\nabla c_j, \\qquad
  \\mu_j = \\max(0, \\lambda_j - \\rho c_j(u)) \\ge 0.$$

``L`` is C^1 in ``u``, equals ``f - lambda^T c + rho/2 |c|^2`` where ``lambda_j > rho c_j``
and ``f - lambda_j^2 / (2 rho)`` (no ``c_j`` dependence) where the constraint is slack.
Its gradient is the gradient of the ordinary Lagrangian ``f - mu^T c`` at the first-order
multiplier estimate ``mu``, which is what the outer loop adopts: ``lambda <- mu``.

**Inner solver.** Spectral projected gradient with a non-monotone Armijo search (SPG,
Birgin, Martinez & Raydan 2000), the inner solver of ALGENCAN's box subproblems:
``d = clip(u - s g, 0, 1) - u`` with the Barzilai-Borwein step ``s = (dx.dx) / (dx.dg)``
(clipped to ``[s_min, s_max]``), trial ``u + alpha d``, accepted when
``L(u + alpha d) <= max(last M_nm accepted L) + gamma alpha g.d``; else ``alpha`` halves.
A non-finite trial counts as a rejection, so the search backs off from where the model
breaks down. In :func:`minimize` a trial is **value-only**: ``f`` and ``c`` first (a
forward; ``values``, e.g. the fastest forward engine), the Armijo test on them, and the
gradient only where the trial is accepted (:func:`update` evaluates both at every trial).
A gradient is, in ``reverse`` mode, one ``jax.value_and_grad`` of ``L`` (one forward and
one reverse pass through ``f`` and all ``c``, whatever ``M`` is); in ``forward`` mode one
``jax.jacfwd`` of ``(f, c)`` (``P`` tangents carried through one forward pass, so it needs
no reverse pass and runs through an early-exit ``while_loop``).

**Quasi-Newton directions** (``direction = "quasi_newton"``, the default). The spectral
step is replaced by a projected Newton step on a model of the Hessian of ``L`` (Bertsekas,
*Projected Newton methods*, SIAM J. Control Optim. 20, 1982):

$$H = B + \\rho \\sum_{j:\\ \\lambda_j - \\rho c_j > 0} \\nabla c_j \\nabla c_j^T,$$

exact in its second part (the PHR term's Gauss-Newton curvature, known from the forward
Jacobian of every constraint) and with ``B`` a damped BFGS estimate (Powell 1978) of the
Lagrangian Hessian ``grad^2 (f - mu^T c)``, updated from ``s = u_+ - u`` and ``y =
grad_u(f - mu^T c)(u_+) - grad_u(f - mu^T c)(u)`` at the new ``mu``. In reverse mode the
Jacobian is not formed: ``B`` estimates ``grad^2 L`` itself (``y`` the change of ``grad L``
within an inner iteration) and ``H = B``. Variables at a bound whose gradient points out
of the box are held (the binding set, tolerance ``min(0.01, ||pg||)``); the others take
``d = -H_F^{-1} g_F``, capped at ``max_step`` in the max norm and projected on the box,
``d <- clip(u + d, 0, 1) - u``; the same Armijo test decides and ``alpha`` halves. Where
that is not a descent direction (``g . d >= 0``) the spectral one is used. ``B`` starts as
``I / s_0`` and is rescaled by ``y.y / s.y`` at its first update.

**Outer loop.** When the projected gradient ``||u - clip(u - grad L, 0, 1)||_inf`` falls
below the inner tolerance ``eps_k``, after ``inner_max`` accepted inner steps, or when the
line search fails: ``lambda <- min(mu, lambda_max)``; ``rho <- rho_growth rho`` unless the
infeasibility-complementarity measure ``V = max_j |min(c_j, lambda_j / rho)|`` fell to
``tau`` times its last value; ``eps_{k+1} = max(tol, eps_shrink eps_k)``. In reverse mode
the next evaluation is at ``u`` itself (the new ``L`` needs a new gradient); forward mode
keeps the Jacobian of ``(f, c)`` at ``u`` and forms the new gradient from it.

**Stopping.** Each start stops on its own, frozen while the others go on (:class:`Stop`):
``kkt`` when its KKT residual

$$r = \\max\\left(\\|u - \\mathrm{clip}(u - \\nabla_u(f - \\mu^T c), 0, 1)\\|_\\infty,\\;
  \\max_j \\max(0, -c_j),\\; \\max_j |\\min(\\mu_j, c_j)|\\right)$$

(stationarity on the box, feasibility, complementarity) is at most ``tol``; ``budget``
when its evaluations reach ``max_evals``; ``nonfinite`` when ``f``, ``c`` or the gradient
is not finite at the start.

The solver is pure functions over a pytree (optax style): :func:`init` evaluates the
starts, :func:`update` does one evaluation per start, :func:`minimize` loops them on the
host. ``fun(u, aux) -> (f, c)`` is written for one start, ``u`` of shape (P,), and
``vmap``-ped over the starts (``aux``: per-start data, a pytree with the start axis, or
``None``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from strider_jax.core.config import is_integer, is_real, plain_numbers
from strider_jax.refine.stop import Stop

__all__ = [
    "ALSettings",
    "ALState",
    "ALResult",
    "al_value",
    "init",
    "update",
    "minimize",
    "kkt_residual",
    "compiled_evaluate",
    "difference_evaluate",
    "DERIVATIVES",
]

DERIVATIVES: tuple[str, ...] = ("reverse", "forward", "differences")
"""The values of :attr:`ALSettings.derivatives`."""

Fun = Callable[[jax.Array, Any], tuple[jax.Array, jax.Array]]
"""``fun(u (P,), aux) -> (f (), c (M,))`` for one start."""

BatchFun = Callable[[jax.Array, Any], tuple[jax.Array, jax.Array]]
"""``fun(u (N, P), aux) -> (f (N,), c (N, M))`` for N independent starts at once."""


@dataclass(frozen=True)
class ALSettings:
    """Static settings of the augmented-Lagrangian solver (module docstring).

    Attributes:
        tol: KKT residual at which a start stops (``kkt``) [unit of u and c].
        max_evals: value-and-gradient evaluations per start at most (``budget``).
        rho0: initial penalty ``rho``.
        rho_growth: factor of ``rho`` when ``V`` did not fall enough.
        rho_max: largest ``rho``.
        tau: ``V`` must fall to ``tau`` times its last value to keep ``rho``.
        lambda_max: largest multiplier (safeguard of the PHR update).
        eps0: first inner tolerance on the projected gradient of ``L``.
        eps_shrink: factor of the inner tolerance per outer iteration.
        step0: length of the first step, ``||alpha d||_inf`` (fraction of the box).
        step_min, step_max: bounds of the spectral step ``s``.
        gamma: Armijo constant.
        nonmonotone: ``M_nm``, accepted values the Armijo test compares against.
        alpha_min: the line search fails (and forces an outer update) below this ``alpha``.
        derivatives: ``reverse`` (one ``value_and_grad`` of ``L``: one forward and one
            reverse pass, whatever ``M``), ``forward`` (``jacfwd`` of ``(f, c)``: P
            tangents in one forward pass, which also works through an early-exit
            ``while_loop``; the Jacobian is kept, so an outer update needs no new
            evaluation) or ``differences`` (forward differences of ``(f, c)``: the point
            and its ``P`` neighbours ``u + h e_p`` in one call of the value function, so
            it runs on a forward-only engine such as the kernel engine; the Jacobian is
            kept as in forward mode; :func:`difference_evaluate`).
        fd_step: ``h`` of ``differences``, in units of the box (a neighbour past the upper
            bound is taken at ``u - h e_p``).
        direction: ``quasi_newton`` (projected Newton on ``B + rho J_A^T J_A``, module
            docstring) or ``spg`` (the spectral projected gradient alone).
        max_step: largest quasi-Newton step ``||d||_inf`` (fraction of the box).
        inner_max: accepted inner steps after which the outer update comes even if the
            projected gradient is still above ``eps_k`` (ALGENCAN's inner-iteration limit:
            the penalty and multipliers keep up with an inner problem that converges
            slowly).
        chunk: starts per gradient call of :func:`minimize` (0: all N in one call); the
            starts that need a gradient are gathered into calls of this many rows, so a
            rejected trial costs its forward only (``differences``: one call of every
            start's neighbours, whose cost is per design on the kernel engine).
    """

    tol: float = 1e-5
    max_evals: int = 200
    rho0: float = 10.0
    rho_growth: float = 10.0
    rho_max: float = 1e8
    tau: float = 0.5
    lambda_max: float = 1e8
    eps0: float = 1e-2
    eps_shrink: float = 0.1
    step0: float = 0.05
    step_min: float = 1e-10
    step_max: float = 1e10
    gamma: float = 1e-4
    nonmonotone: int = 5
    alpha_min: float = 1e-8
    derivatives: str = "reverse"
    fd_step: float = 1e-6
    direction: str = "quasi_newton"
    max_step: float = 0.25
    inner_max: int = 10
    chunk: int = 0

    def __post_init__(self) -> None:
        if self.derivatives not in DERIVATIVES:
            raise ValueError(f"derivatives = {self.derivatives!r} is invalid; allowed: "
                             f"{'|'.join(DERIVATIVES)}")
        if self.direction not in ("quasi_newton", "spg"):
            raise ValueError(f"direction = {self.direction!r} is invalid; allowed: "
                             "quasi_newton|spg")
        for name in ("max_evals", "nonmonotone", "inner_max"):
            value = getattr(self, name)
            if not (is_integer(value) and value >= 1):
                raise ValueError(f"{name} = {value!r} is invalid; allowed: int >= 1")
        if not (is_integer(self.chunk) and self.chunk >= 0):
            raise ValueError(f"chunk = {self.chunk!r} is invalid; allowed: int >= 0 (0 = all)")
        for f in dataclasses.fields(self):
            if f.name in ("max_evals", "nonmonotone", "inner_max", "derivatives",
                          "direction", "chunk"):
                continue
            value = getattr(self, f.name)
            if not (is_real(value) and math.isfinite(value) and value > 0.0):
                raise ValueError(f"{f.name} = {value!r} is invalid; allowed: finite > 0")
        for name in ("tau", "eps_shrink", "gamma"):
            if not getattr(self, name) < 1.0:
                raise ValueError(f"{name} = {getattr(self, name)!r} is invalid; allowed (0, 1)")
        if self.rho_growth <= 1.0:
            raise ValueError(f"rho_growth = {self.rho_growth!r} is invalid; allowed: > 1")
        plain_numbers(self)

    def replace(self, **changes: Any) -> ALSettings:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)


def al_value(f: jax.Array, c: jax.Array, lam: jax.Array, rho: jax.Array) -> jax.Array:
    """PHR augmented Lagrangian ``f + sum_j [max(0, lam_j - rho c_j)^2 - lam_j^2] / (2 rho)``.

    Args:
        f: objective, ().
        c: constraints (>= 0 when satisfied), (M,).
        lam: multipliers >= 0, (M,).
        rho: penalty > 0, ().
    """
    mu = jnp.maximum(0.0, lam - rho * c)
    return f + jnp.sum(mu**2 - lam**2) / (2.0 * rho)


def _pg(u: jax.Array, g: jax.Array) -> jax.Array:
    """Projected-gradient norm ``||u - clip(u - g, 0, 1)||_inf``."""
    return jnp.max(jnp.abs(u - jnp.clip(u - g, 0.0, 1.0)), axis=-1)


def kkt_residual(u: jax.Array, grad_lagrangian: jax.Array, c: jax.Array,
                 mu: jax.Array) -> jax.Array:
    """KKT residual ``max(stationarity, infeasibility, complementarity)`` (module docstring).

    Args:
        u: point in the box, (..., P).
        grad_lagrangian: ``grad f - sum_j mu_j grad c_j`` at ``u``, (..., P).
        c: constraints, (..., M).
        mu: multipliers >= 0, (..., M).
    """
    stat = _pg(u, grad_lagrangian)
    if c.shape[-1] == 0:
        return stat
    infeas = jnp.max(jnp.maximum(0.0, -c), axis=-1)
    comp = jnp.max(jnp.abs(jnp.minimum(mu, c)), axis=-1)
    return jnp.maximum(stat, jnp.maximum(infeas, comp))


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ALState:
    """Per-start solver state; every field has the leading start axis N.

    Attributes:
        u: accepted iterate, (N, P). f, c: objective and constraints there, (N,), (N, M).
        value: ``L_rho(u, lam)``, (N,). grad: its gradient, (N, P).
        mu: ``max(0, lam - rho c)`` at ``u``, (N, M). lam: multipliers, (N, M).
        rho: penalty, (N,). eps: inner tolerance, (N,). violation: last ``V``, (N,).
        direction: search direction ``d``, (N, P). alpha: its multiplier, (N,).
        spectral: spectral step ``s``, (N,). hessian: the BFGS matrix ``B``, (N, P, P).
        recent: last accepted ``L`` values, (N, M_nm).
        refresh: the next evaluation is at ``u`` (after an outer update), (N,) bool.
        best_u, best_f: lowest ``f`` at an accepted point with ``c >= -slack`` (``inf`` if
            none). slack: per-constraint slack of that test, (N, M) (default ``tol``).
        kkt: KKT residual at ``u``, (N,). iterations: accepted points, (N,).
        inner: accepted steps since the last outer update, (N,).
        evaluations: evaluations (the start's and every trial's value), (N,).
        gradients: gradient (or Jacobian) evaluations, (N,): the start's and one per
            accepted trial or refresh (:func:`minimize`; :func:`update` gives every trial
            one). outer: outer updates, (N,).
        stop: :class:`Stop` codes, (N,) int32.
        jac_f, jac_c: ``grad f`` (N, P) and ``dc/du`` (N, M, P) at ``u`` (``derivatives =
            forward``; zeros, (N, P) and (N, M, 0), in reverse mode).
    """

    u: jax.Array
    f: jax.Array
    c: jax.Array
    value: jax.Array
    grad: jax.Array
    mu: jax.Array
    lam: jax.Array
    rho: jax.Array
    eps: jax.Array
    violation: jax.Array
    direction: jax.Array
    alpha: jax.Array
    spectral: jax.Array
    hessian: jax.Array
    recent: jax.Array
    refresh: jax.Array
    best_u: jax.Array
    best_f: jax.Array
    slack: jax.Array
    kkt: jax.Array
    iterations: jax.Array
    inner: jax.Array
    evaluations: jax.Array
    gradients: jax.Array
    outer: jax.Array
    stop: jax.Array
    jac_f: jax.Array
    jac_c: jax.Array


def _evaluate(fun: Fun, u: jax.Array, aux: Any, lam: jax.Array, rho: jax.Array,
              derivatives: str = "reverse", batched: bool = False,
              fd_step: float = 1e-6) -> tuple[jax.Array, ...]:
    """``(L, grad L, f, c, jac_f, jac_c)`` of N starts (one evaluation each); ``batched``:
    ``fun`` takes all N starts at once (:func:`minimize`)."""
    if derivatives == "differences":
        return difference_evaluate(fun if batched else jax.vmap(fun), u, aux, lam, rho, fd_step)
    if batched:
        return _evaluate_batched(fun, u, aux, lam, rho, derivatives)

    def reverse(x: jax.Array, a: Any, lm: jax.Array, r: jax.Array):
        def lagr(y: jax.Array):
            f, c = fun(y, a)
            return al_value(f, c, lm, r), (f, c)

        (value, (f, c)), g = jax.value_and_grad(lagr, has_aux=True)(x)
        return value, g, f, c, jnp.zeros_like(g), jnp.zeros((c.shape[0], 0), g.dtype)

    def forward(x: jax.Array, a: Any, lm: jax.Array, r: jax.Array):
        def stacked(y: jax.Array):
            f, c = fun(y, a)
            out = jnp.concatenate([jnp.reshape(f, (1,)), c])
            return out, out

        jac, out = jax.jacfwd(stacked, has_aux=True)(x)
        f, c, jf, jc = out[0], out[1:], jac[0], jac[1:]
        value, g = _lagrangian(f, c, jf, jc, lm, r)
        return value, g, f, c, jf, jc

    one = forward if derivatives == "forward" else reverse
    return jax.vmap(one)(u, aux, lam, rho)


def _evaluate_batched(fun: BatchFun, u: jax.Array, aux: Any, lam: jax.Array, rho: jax.Array,
                      derivatives: str) -> tuple[jax.Array, ...]:
    """:func:`_evaluate` of a batched ``fun``. Reverse: one ``value_and_grad`` of
    ``sum_n L_n`` (the starts are independent, so its gradient's row ``n`` is ``grad L_n``);
    forward: ``P`` tangents ``e_p`` of every row at once (``vmap`` of ``jvp``)."""
    if derivatives == "reverse":
        def total(x: jax.Array):
            f, c = fun(x, aux)
            value = _al_rows(f, c, lam, rho)
            return jnp.sum(value), (value, f, c)

        (_, (value, f, c)), g = jax.value_and_grad(total, has_aux=True)(u)
        return value, g, f, c, jnp.zeros_like(g), jnp.zeros((*c.shape, 0), g.dtype)
    p = u.shape[-1]
    (f, c), (df, dc) = jax.vmap(
        lambda e: jax.jvp(lambda x: fun(x, aux), (u,), (jnp.broadcast_to(e, u.shape),)),
        out_axes=(None, 0))(jnp.eye(p, dtype=u.dtype))
    jf, jc = jnp.moveaxis(df, 0, -1), jnp.moveaxis(dc, 0, -1)
    value, g = _lagrangian(f, c, jf, jc, lam, rho)
    return value, g, f, c, jf, jc


def difference_evaluate(values: BatchFun, u: jax.Array, aux: Any, lam: jax.Array,
                        rho: jax.Array, step: float = 1e-6,
                        at: tuple[jax.Array, jax.Array] | None = None,
                        need: np.ndarray | None = None) -> tuple[jax.Array, ...]:
    """:func:`_evaluate`'s ``(L, grad L, f, c, jac_f, jac_c)`` of N starts by forward
    differences: one call of ``values`` on the ``N (P + 1)`` points ``u`` and
    ``u + s_p h e_p`` (``s_p = -1`` where ``u_p + h > 1``, else 1),

    $$\\partial_p F(u) \\approx \\frac{F(u + s_p h e_p) - F(u)}{s_p h},
      \\qquad F = (f, c),$$

    so ``values`` may be a host function on a forward-only engine (the kernel engine); it
    is traceable when ``values`` is and ``need`` is None. Error ``O(h |F''|)`` plus rounding
    ``O(eps |F| / h)``.

    Args:
        values: ``values(u (K, P), aux (K,)) -> (f (K,), c (K, M))``.
        u: points, (N, P) in [0, 1]; aux: per-start data (N,) or None.
        lam, rho: multipliers (N, M) and penalties (N,) of ``L``.
        step: ``h`` (units of the box).
        at: ``(f (N,), c (N, M))`` at ``u`` where already known (a trial's forward, by the
            same ``values``): then only the ``N P`` neighbours are evaluated.
        need: (N,) bool, with ``at``, on the host: only the neighbours of these starts
            are evaluated; the others get zero derivatives (:func:`minimize`: a start whose
            trial was rejected needs none). The arrays keep their N rows, so the programs
            around ``values`` compile once.
    """
    points, h = _neighbours(u, step, at is None)
    n, k, p = points.shape
    if need is None:
        rows = None if aux is None else jax.tree.map(lambda x: jnp.repeat(x, k, axis=0), aux)
        f_all, c_all = values(points.reshape(n * k, p), rows)
    else:
        if at is None:
            raise ValueError("difference_evaluate: need requires at (f, c at u)")
        f_all, c_all = _needed_values(values, np.asarray(points), aux, np.asarray(need), at)
    return _differences(jnp.asarray(f_all), jnp.asarray(c_all), at, h, lam, rho)


@partial(jax.jit, static_argnums=(1, 2))
def _neighbours(u: jax.Array, step: float, with_u: bool) -> tuple[jax.Array, jax.Array]:
    """The points of :func:`difference_evaluate`, (N, P (+ 1), P) (``u`` first where
    ``with_u``), and the signed steps ``h`` (N, P)."""
    p = u.shape[1]
    h = step * jnp.where(u + step <= 1.0, 1.0, -1.0)
    points = u[:, None] + h[:, :, None] * jnp.eye(p, dtype=u.dtype)[None]
    if with_u:
        points = jnp.concatenate([u[:, None], points], axis=1)
    return points, h


def _needed_values(values: BatchFun, points: np.ndarray, aux: Any, need: np.ndarray,
                   at: tuple[jax.Array, jax.Array]) -> tuple[np.ndarray, np.ndarray]:
    """``f`` (N, K) and ``c`` (N, K, M) at the points (N, K, P) of the starts in ``need``
    (host arrays; ``values`` is called on those starts' points only); the other starts'
    rows repeat ``at`` (zero differences)."""
    n, k, p = points.shape
    idx = np.flatnonzero(need)
    f_all = np.repeat(np.asarray(at[0])[:, None], k, axis=1)
    c_all = np.repeat(np.asarray(at[1])[:, None], k, axis=1)
    if len(idx):
        rows = None if aux is None else jax.tree.map(
            lambda x: np.repeat(np.asarray(x)[idx], k, axis=0), aux)
        f_sub, c_sub = values(points[idx].reshape(len(idx) * k, p), rows)
        f_all[idx] = np.reshape(np.asarray(f_sub), (len(idx), k))
        c_all[idx] = np.reshape(np.asarray(c_sub), (len(idx), k, -1))
    return f_all, c_all


@jax.jit
def _differences(f_all: jax.Array, c_all: jax.Array, at: tuple[jax.Array, jax.Array] | None,
                 h: jax.Array, lam: jax.Array, rho: jax.Array) -> tuple[jax.Array, ...]:
    """The forward differences and ``L``, ``grad L`` of :func:`difference_evaluate`."""
    n = h.shape[0]
    f_all = jnp.reshape(f_all, (n, -1))
    c_all = jnp.reshape(c_all, (n, f_all.shape[1], -1))
    if at is None:
        f, c, f_all, c_all = f_all[:, 0], c_all[:, 0], f_all[:, 1:], c_all[:, 1:]
    else:
        f, c = jnp.asarray(at[0]), jnp.asarray(at[1])
    jf = (f_all - f[:, None]) / h
    jc = jnp.swapaxes((c_all - c[:, None]) / h[:, :, None], 1, 2)
    value, g = _lagrangian(f, c, jf, jc, lam, rho)
    return value, g, f, c, jf, jc


def _keeps_jacobian(s: ALSettings) -> bool:
    """Whether the evaluations return the constraints' Jacobian (forward mode, differences)."""
    return s.derivatives != "reverse"


def _lagrangian(f: jax.Array, c: jax.Array, jf: jax.Array, jc: jax.Array, lam: jax.Array,
                rho: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``L`` and ``grad L = grad f - jc^T mu`` from the Jacobian (one start or a batch)."""
    mu = jnp.maximum(0.0, lam - rho[..., None] * c)
    return _al_rows(f, c, lam, rho), jf - jnp.einsum("...m,...mp->...p", mu, jc)


def _al_rows(f: jax.Array, c: jax.Array, lam: jax.Array, rho: jax.Array) -> jax.Array:
    """:func:`al_value` of each start: ``f`` (...,), ``c`` and ``lam`` (..., M), ``rho``
    (...,)."""
    mu = jnp.maximum(0.0, lam - rho[..., None] * c)
    return f + jnp.sum(mu**2 - lam**2, axis=-1) / (2.0 * rho)


@functools.lru_cache(maxsize=16)
def compiled_evaluate(fun: Fun | BatchFun, derivatives: str = "reverse", batched: bool = False,
                      fd_step: float = 1e-6) -> Callable[..., tuple[jax.Array, ...]]:
    """``jit(evaluate)(u, aux, lam, rho) -> (L, grad L, f, c, jac_f, jac_c)`` of N starts
    for ``fun`` (``batched``: a :data:`BatchFun`), cached per function object and mode (so
    a caller that times it shares its compilation with :func:`minimize`). For
    ``differences`` through a host-side ``fun`` (the kernel engine) use
    :func:`difference_evaluate` unjitted (:func:`minimize` does)."""
    return jax.jit(partial(_evaluate, fun, derivatives=derivatives, batched=batched,
                           fd_step=fd_step))


def _rows(mask: jax.Array, new: jax.Array, old: jax.Array) -> jax.Array:
    return jnp.where(mask.reshape(mask.shape + (1,) * (new.ndim - 1)), new, old)


def _direction(u: jax.Array, g: jax.Array, spectral: jax.Array) -> jax.Array:
    return jnp.clip(u - spectral[:, None] * g, 0.0, 1.0) - u


def _model_hessian(hessian: jax.Array, jac_c: jax.Array, c: jax.Array, lam: jax.Array,
                   rho: jax.Array) -> jax.Array:
    """``H = B + rho sum_{lam_j > rho c_j} grad c_j grad c_j^T``, (N, P, P) (``B`` alone
    when no Jacobian is kept)."""
    if jac_c.shape[-1] != hessian.shape[-1] or jac_c.shape[-2] == 0:
        return hessian
    active = (lam - rho[:, None] * c > 0.0).astype(hessian.dtype)
    return hessian + rho[:, None, None] * jnp.einsum("nm,nmp,nmq->npq", active, jac_c, jac_c)


def _newton_direction(u: jax.Array, g: jax.Array, hessian: jax.Array,
                      fallback: jax.Array, max_step: float) -> jax.Array:
    """Projected Newton direction on the free variables (module docstring), ``fallback``
    where it is not a descent direction, (N, P)."""
    p = u.shape[-1]
    tol = jnp.minimum(0.01, _pg(u, g))[:, None]
    free = ~(((u <= tol) & (g > 0.0)) | ((u >= 1.0 - tol) & (g < 0.0)))
    eye = jnp.eye(p, dtype=u.dtype)
    pair = free[:, :, None] & free[:, None, :]
    diag = jnp.diagonal(hessian, axis1=-2, axis2=-1)
    reduced = jnp.where(pair, hessian, 0.0) + eye * jnp.where(free, 0.0, diag)[:, :, None]
    d = -jnp.linalg.solve(reduced, g[..., None])[..., 0]
    d = jnp.where(free, d, 0.0)
    size = jnp.max(jnp.abs(d), axis=-1, keepdims=True)
    d = d * jnp.minimum(1.0, max_step / jnp.maximum(size, 1e-300))
    d = jnp.clip(u + d, 0.0, 1.0) - u
    ok = jnp.all(jnp.isfinite(d), axis=-1) & (jnp.sum(g * d, axis=-1) < 0.0)
    return _rows(ok, d, fallback)


def _search_direction(u: jax.Array, g: jax.Array, spectral: jax.Array, hessian: jax.Array,
                      jac_c: jax.Array, c: jax.Array, lam: jax.Array, rho: jax.Array,
                      settings: ALSettings) -> jax.Array:
    """The next search direction, (N, P)."""
    spg = _direction(u, g, spectral)
    if settings.direction == "spg":
        return spg
    model = _model_hessian(hessian, jac_c, c, lam, rho)
    return _newton_direction(u, g, model, spg, settings.max_step)


def _bfgs(hessian: jax.Array, s: jax.Array, y: jax.Array, first: jax.Array) -> jax.Array:
    """Damped BFGS update of ``B`` with step ``s`` and gradient change ``y`` (Powell's
    damping keeps ``B`` positive definite: ``y <- theta y + (1 - theta) B s`` with ``theta``
    such that ``s.y >= 0.2 s.B s``); at ``first``, ``B`` is first rescaled to
    ``(y.y / s.y) I``. Rows with a tiny or non-finite step are left alone."""
    p = s.shape[-1]
    sy0 = jnp.sum(s * y, axis=-1)
    yy = jnp.sum(y * y, axis=-1)
    scale = jnp.where(sy0 > 0.0, yy / jnp.where(sy0 > 0.0, sy0, 1.0), 1.0)
    b = jnp.where((first & (sy0 > 0.0))[:, None, None],
                  scale[:, None, None] * jnp.eye(p, dtype=s.dtype), hessian)
    bs = jnp.einsum("npq,nq->np", b, s)
    sbs = jnp.sum(s * bs, axis=-1)
    theta = jnp.where(sy0 >= 0.2 * sbs, 1.0, 0.8 * sbs / jnp.maximum(sbs - sy0, 1e-300))
    y = theta[:, None] * y + (1.0 - theta[:, None]) * bs
    sy = jnp.sum(s * y, axis=-1)
    ok = ((jnp.sum(s * s, axis=-1) > 1e-24) & (sbs > 0.0) & (sy > 0.0)
          & jnp.all(jnp.isfinite(y), axis=-1))
    safe_sy = jnp.where(ok, sy, 1.0)[:, None, None]
    safe_sbs = jnp.where(ok, sbs, 1.0)[:, None, None]
    new = b + y[:, :, None] * y[:, None, :] / safe_sy - bs[:, :, None] * bs[:, None, :] / safe_sbs
    return _rows(ok, new, hessian)


def _finite_rows(*arrays: jax.Array) -> jax.Array:
    ok = None
    for x in arrays:
        fin = jnp.isfinite(x) if x.ndim == 1 else jnp.all(jnp.isfinite(x), axis=-1)
        ok = fin if ok is None else ok & fin
    return ok


def init(fun: Fun, u0: jax.Array, aux: Any = None, settings: ALSettings | None = None,
         lam0: jax.Array | None = None, slack: Any = None) -> ALState:
    """Evaluate N starts and set up the solver (one evaluation per start).

    Args:
        fun: ``fun(u, aux) -> (f, c)`` for one start.
        u0: start points, (N, P); clipped into the box.
        aux: per-start data with leading axis N (or None).
        settings: solver settings.
        lam0: initial multipliers, (N, M) (default 0).
        slack: per-constraint slack of the best-point test ``c >= -slack``, (M,) or (N, M)
            (default ``tol``).
    """
    settings = settings or ALSettings()
    u, lam, rho = _start(fun, u0, aux, settings, lam0)
    return _init_state(u, lam, rho, _slack(slack, lam, settings),
                       *_evaluate(fun, u, aux, lam, rho, settings.derivatives,
                                  fd_step=settings.fd_step), settings)


def _slack(slack: Any, lam: jax.Array, settings: ALSettings) -> jax.Array:
    if slack is None:
        return jnp.full(lam.shape, settings.tol, lam.dtype)
    out = jnp.broadcast_to(jnp.asarray(slack, lam.dtype), lam.shape)
    if not bool(jnp.all(jnp.isfinite(out) & (out >= 0.0))):
        raise ValueError("slack must be finite and >= 0")
    return out


def _start(fun: Fun, u0: Any, aux: Any, settings: ALSettings,
           lam0: Any) -> tuple[jax.Array, jax.Array, jax.Array]:
    u = jnp.clip(jnp.asarray(u0), 0.0, 1.0)
    n = u.shape[0]
    m = jax.eval_shape(lambda x, a: jax.vmap(fun)(x, a), u, aux)[1].shape[-1]
    lam = jnp.zeros((n, m), u.dtype) if lam0 is None else jnp.asarray(lam0, u.dtype)
    return u, lam, jnp.full((n,), settings.rho0, u.dtype)


def _init_state(u: jax.Array, lam: jax.Array, rho: jax.Array, slack: jax.Array,
                value: jax.Array, g: jax.Array,
                f: jax.Array, c: jax.Array, jac_f: jax.Array, jac_c: jax.Array,
                settings: ALSettings) -> ALState:
    n, m = lam.shape
    dtype = u.dtype
    finite = _finite_rows(value, g, f, c)
    mu = jnp.maximum(0.0, lam - rho[:, None] * c)
    gnorm = jnp.max(jnp.abs(g), axis=-1)
    spectral = settings.step0 / jnp.maximum(gnorm, 1e-12)
    spectral = jnp.clip(spectral, settings.step_min, settings.step_max)
    kkt = kkt_residual(u, g, c, mu)
    p = u.shape[-1]
    hessian = jnp.eye(p, dtype=dtype)[None] / spectral[:, None, None]
    hessian = jnp.where(jnp.isfinite(hessian), hessian, jnp.eye(p, dtype=dtype))
    feasible = finite & (jnp.all(c >= -slack, axis=-1) if m else True)
    stop = jnp.where(~finite, int(Stop.NONFINITE),
                     jnp.where(kkt <= settings.tol, int(Stop.KKT), int(Stop.RUNNING)))
    stop = jnp.where((stop == int(Stop.RUNNING)) & (settings.max_evals <= 1), int(Stop.BUDGET),
                     stop).astype(jnp.int32)
    inf = jnp.full((n,), jnp.inf, dtype)
    viol = jnp.max(jnp.abs(jnp.minimum(c, lam / rho[:, None])), axis=-1) if m else inf * 0
    return ALState(
        u=u, f=f, c=c, value=value, grad=g, mu=mu, lam=lam, rho=rho,
        eps=jnp.full((n,), settings.eps0, dtype), violation=jnp.where(finite, viol, jnp.inf),
        direction=_search_direction(u, g, spectral, hessian, jac_c, c, lam, rho, settings),
        alpha=jnp.ones((n,), dtype), spectral=spectral, hessian=hessian,
        recent=jnp.broadcast_to(value[:, None], (n, settings.nonmonotone)),
        refresh=jnp.zeros((n,), bool), best_u=u, best_f=jnp.where(feasible, f, inf),
        slack=slack, kkt=kkt, iterations=jnp.zeros((n,), jnp.int32),
        inner=jnp.zeros((n,), jnp.int32),
        evaluations=jnp.ones((n,), jnp.int32), gradients=jnp.ones((n,), jnp.int32),
        outer=jnp.zeros((n,), jnp.int32), stop=stop,
        jac_f=jac_f, jac_c=jac_c,
    )


def update(fun: Fun, state: ALState, aux: Any = None,
           settings: ALSettings | None = None) -> ALState:
    """One evaluation per running start: a line-search trial or a refresh after an outer
    update (module docstring). Stopped starts are returned unchanged."""
    settings = settings or ALSettings()
    trial = _trial(state)
    return _accept(state, trial, *_evaluate(fun, trial, aux, state.lam, state.rho,
                                            settings.derivatives, fd_step=settings.fd_step),
                   settings)


def _trial(state: ALState) -> jax.Array:
    """The point the next evaluation is at, (N, P)."""
    return jnp.where(state.refresh[:, None], state.u,
                     jnp.clip(state.u + state.alpha[:, None] * state.direction, 0.0, 1.0))


def _acceptable(state: ALState, value: jax.Array, finite: jax.Array,
                s: ALSettings) -> jax.Array:
    """Whether each trial is accepted: finite, and the non-monotone Armijo test
    ``L <= max(recent) + gamma alpha g.d`` (any finite point on a refresh), (N,) bool."""
    slope = jnp.sum(state.grad * state.direction, axis=-1)
    reference = jnp.max(state.recent, axis=-1)
    armijo = finite & (value <= reference + s.gamma * state.alpha * slope)
    return jnp.where(state.refresh, finite, armijo)


def _screen(state: ALState, f: jax.Array, c: jax.Array, s: ALSettings
            ) -> tuple[jax.Array, jax.Array]:
    """The trials' ``L`` from their values alone and which running starts need a gradient
    (those :func:`_acceptable` so far), ``((N,), (N,) bool)``."""
    value = _al_rows(f, c, state.lam, state.rho)
    running = state.stop == int(Stop.RUNNING)
    return value, running & _acceptable(state, value, _finite_rows(value, f, c), s)


def _accept(state: ALState, trial: jax.Array, value: jax.Array, g: jax.Array, f: jax.Array,
            c: jax.Array, jac_f: jax.Array, jac_c: jax.Array, s: ALSettings) -> ALState:
    running = state.stop == int(Stop.RUNNING)
    accept = running & _acceptable(state, value, _finite_rows(value, g, f, c), s)
    failed_search = running & ~accept & (0.5 * state.alpha < s.alpha_min)

    # accepted point, its spectral step
    dx = trial - state.u
    dg = g - state.grad
    sy = jnp.sum(dx * dg, axis=-1)
    ss = jnp.sum(dx * dx, axis=-1)
    bb = jnp.where(sy > 0.0, ss / jnp.where(sy > 0.0, sy, 1.0), s.step_max)
    step_taken = accept & ~state.refresh
    spectral = jnp.where(step_taken, jnp.clip(bb, s.step_min, s.step_max), state.spectral)
    if s.direction == "quasi_newton":
        if _keeps_jacobian(s):
            # y of the Lagrangian f - mu^T c at the new multiplier estimate
            mu_new = jnp.maximum(0.0, state.lam - state.rho[:, None] * c)
            dgl = (jac_f - state.jac_f) - jnp.einsum("nm,nmp->np", mu_new,
                                                      jac_c - state.jac_c)
        else:
            dgl = dg
        hessian = _rows(step_taken, _bfgs(state.hessian, dx, dgl, state.iterations == 0),
                        state.hessian)
    else:
        hessian = state.hessian
    u = _rows(accept, trial, state.u)
    f_new = jnp.where(accept, f, state.f)
    c_new = _rows(accept, c, state.c)
    value_new = jnp.where(accept, value, state.value)
    g_new = _rows(accept, g, state.grad)
    mu = jnp.maximum(0.0, state.lam - state.rho[:, None] * c_new)
    recent = jnp.where(
        state.refresh[:, None], value[:, None],
        jnp.concatenate([state.recent[:, 1:], value[:, None]], axis=-1))
    recent = _rows(accept, recent, state.recent)
    kkt = kkt_residual(u, g_new, c_new, mu)
    m = c_new.shape[-1]
    feasible = accept & (jnp.all(c_new >= -state.slack, axis=-1) if m else True)
    better = feasible & (f_new < state.best_f)

    # outer update where the inner problem is solved (or cannot be solved further)
    pg = _pg(u, g_new)
    converged = running & (kkt <= s.tol) & (accept | state.refresh)
    inner = state.inner + step_taken.astype(jnp.int32)
    outer = running & ~converged & ((accept & ((pg <= state.eps) | (inner >= s.inner_max)))
                                    | failed_search)
    lam_new = jnp.minimum(mu, s.lambda_max)
    viol = (jnp.max(jnp.abs(jnp.minimum(c_new, lam_new / state.rho[:, None])), axis=-1)
            if m else jnp.zeros_like(state.rho))
    grow = viol > s.tau * state.violation
    rho_new = jnp.where(outer & grow, jnp.minimum(state.rho * s.rho_growth, s.rho_max),
                        state.rho)

    evaluations = state.evaluations + running.astype(jnp.int32)
    stop = jnp.where(converged, int(Stop.KKT),
                     jnp.where(running & (evaluations >= s.max_evals), int(Stop.BUDGET),
                               state.stop)).astype(jnp.int32)

    jf = _rows(accept, jac_f, state.jac_f)
    jc = _rows(accept, jac_c, state.jac_c)
    lam_out = _rows(outer, lam_new, state.lam)
    refresh = outer
    if _keeps_jacobian(s):
        # the Jacobian at u is known: the new L and its gradient need no new evaluation
        value_o, g_o = _lagrangian(f_new, c_new, jf, jc, lam_out, rho_new)
        value_new = jnp.where(outer, value_o, value_new)
        g_new = _rows(outer, g_o, g_new)
        mu = _rows(outer, jnp.maximum(0.0, lam_out - rho_new[:, None] * c_new), mu)
        recent = _rows(outer, jnp.broadcast_to(value_o[:, None], recent.shape), recent)
        refresh = jnp.zeros_like(outer)
    new_direction = _search_direction(u, g_new, spectral, hessian, jc, c_new, lam_out,
                                      rho_new, s)
    if _keeps_jacobian(s):
        direction = _rows(accept | outer, new_direction, state.direction)
    else:
        direction = _rows(accept & ~outer, new_direction, state.direction)
    alpha = jnp.where(accept, 1.0, jnp.where(running, 0.5 * state.alpha, state.alpha))
    alpha = jnp.where(outer, 1.0, alpha)
    return ALState(
        u=u, f=f_new, c=c_new, value=value_new, grad=g_new, mu=mu,
        lam=lam_out, rho=rho_new,
        eps=jnp.where(outer, jnp.maximum(s.tol, s.eps_shrink * state.eps), state.eps),
        violation=jnp.where(outer, viol, state.violation), direction=direction, alpha=alpha,
        spectral=spectral, hessian=hessian, recent=recent, refresh=refresh,
        best_u=_rows(better, u, state.best_u), best_f=jnp.where(better, f_new, state.best_f),
        slack=state.slack, inner=jnp.where(outer, 0, inner),
        kkt=jnp.where(running, kkt, state.kkt),
        iterations=state.iterations + accept.astype(jnp.int32), evaluations=evaluations,
        gradients=state.gradients + running.astype(jnp.int32),
        outer=state.outer + outer.astype(jnp.int32), stop=stop, jac_f=jf, jac_c=jc,
    )


@dataclass(frozen=True)
class ALResult:
    """Host-side outcome of :func:`minimize` for N starts.

    Attributes:
        u: last accepted points, (N, P). f, c: objective and constraints there.
        multipliers: ``mu`` at ``u`` (the KKT multipliers estimate), (N, M).
        kkt: KKT residual at ``u``, (N,).
        best_u, best_f: lowest ``f`` at an accepted point with ``c >= -slack``, ``inf``
            where none.
        feasible_found: whether a start visited a feasible point, (N,) bool.
        iterations: accepted points after the start, (N,).
        evaluations: evaluations including the start's, (N,) (each a forward).
        gradients: gradient evaluations including the start's, (N,).
        outer: outer (multiplier) updates, (N,).
        stop: :class:`Stop` codes, (N,).
        history: per step ``{f, kkt, max_violation, best_f}`` arrays (T + 1, N) and
            ``wall_s`` (T + 1,), the time since the call began [s].
        wall_s: wall time including compilation [s].
    """

    u: np.ndarray
    f: np.ndarray
    c: np.ndarray
    multipliers: np.ndarray
    kkt: np.ndarray
    best_u: np.ndarray
    best_f: np.ndarray
    feasible_found: np.ndarray
    iterations: np.ndarray
    evaluations: np.ndarray
    gradients: np.ndarray
    outer: np.ndarray
    stop: np.ndarray
    history: dict[str, np.ndarray]
    wall_s: float

    @property
    def stop_labels(self) -> list[str]:
        """:class:`Stop` labels per start."""
        return [Stop(int(x)).label for x in self.stop]


def _take(tree: Any, rows: np.ndarray) -> Any:
    return None if tree is None else jax.tree.map(lambda y: y[rows], tree)


def minimize(fun: Fun | BatchFun, u0: Any, aux: Any = None,
             settings: ALSettings | None = None, log: Callable[[str], None] | None = None,
             log_every: int = 10, slack: Any = None, batched: bool = False,
             values: Callable[[jax.Array, Any], tuple[jax.Array, jax.Array]] | None = None
             ) -> ALResult:
    """Run the solver until every start has stopped; line-search trials are value-only.

    Each round evaluates every start's trial point by ``values`` (a forward: ``f`` and
    ``c``), decides the Armijo test from those values, and only then evaluates the
    gradient (reverse or forward mode, or differences through ``values``,
    ``settings.derivatives``) of the starts whose trial
    is accepted (or that refresh after an outer update), gathered into calls of
    ``settings.chunk`` starts: a rejected trial costs one forward and no gradient. The
    result is the one :func:`update` would give (to rounding between the two programs).

    Args:
        fun: ``fun(u, aux) -> (f, c)`` for one start, or with ``batched`` for all N at
            once (:data:`BatchFun`), traceable; differentiated (not used with
            ``differences``, whose derivatives come from ``values``).
        u0: start points, (N, P).
        aux: per-start data with leading axis N (or None).
        settings: solver settings.
        log: called with a progress line every ``log_every`` evaluations.
        log_every: evaluations between progress lines.
        slack: per-constraint slack of the best-point test ``c >= -slack``, (M,) or
            (N, M) (default ``tol``): e.g. a safety offset the constraints carry, so that
            ``best_u`` is the lowest ``f`` that meets the constraints without the offset.
        batched: ``fun`` takes all N starts (the loop inside it can then stop once the
            whole batch is done, :mod:`strider_jax.engines.reverse`).
        values: ``values(u (N, P), aux) -> (f (N,), c (N, M))``, host-callable, for the
            trials (default the jitted ``fun``): e.g. the fastest forward engine.

    Returns:
        An :class:`ALResult`.

    Example:
        >>> import jax.numpy as jnp
        >>> fun = lambda u, _: (jnp.sum((u - 0.9) ** 2), 1.0 - u[:1] - u[1:])
        >>> res = minimize(fun, jnp.zeros((1, 2)))
        >>> res.stop_labels, res.u.round(3)  # doctest: +SKIP
        (['kkt'], array([[0.5, 0.5]]))
    """
    t0 = time.perf_counter()
    settings = settings or ALSettings()
    u0 = jnp.asarray(u0)
    if u0.ndim != 2:
        raise ValueError(f"u0 must have shape (N, P), got {u0.shape}")
    n = u0.shape[0]
    if values is None:
        values = jax.jit(fun if batched else jax.vmap(fun))
    u = jnp.clip(u0, 0.0, 1.0)
    differences = settings.derivatives == "differences"
    if differences:  # P neighbours per start through values (host-side: not traced)
        evaluate = partial(difference_evaluate, values, step=settings.fd_step)
        at_start = values(u, aux)
        m = np.shape(at_start[1])[-1]
    else:  # one compiled gradient evaluation serves the start, every trial and refresh
        evaluate = compiled_evaluate(fun, settings.derivatives, batched)
        m = jax.eval_shape(fun if batched else jax.vmap(fun), u, aux)[1].shape[-1]
    accept = jax.jit(_accept, static_argnums=8)
    screen = jax.jit(_screen, static_argnums=3)
    lam = jnp.zeros((n, m), u.dtype)
    rho = jnp.full((n,), settings.rho0, u.dtype)
    chunk = settings.chunk or n

    def gradients(points: jax.Array, need: np.ndarray, lam: jax.Array, rho: jax.Array,
                  fill: tuple[jax.Array, ...]) -> tuple[jax.Array, ...]:
        """The evaluation's outputs at the rows ``need``, ``fill`` elsewhere."""
        rows = np.flatnonzero(need)
        if differences:  # the neighbours of the starts in need, in one call; f, c are the
            # trial's (a start whose trial was rejected needs no derivatives: P forwards
            # saved each)
            return evaluate(points, aux, lam, rho, at=(fill[2], fill[3]), need=need)
        if len(rows) == n and chunk == n:
            return evaluate(points, aux, lam, rho)
        out = list(fill)
        for k in range(0, len(rows), chunk):
            part = rows[k:k + chunk]
            pick = np.concatenate([part, np.full(chunk - len(part), part[-1])])
            got = evaluate(points[pick], _take(aux, pick), lam[pick], rho[pick])
            out = [o.at[part].set(g[:len(part)]) for o, g in zip(out, got, strict=True)]
        return tuple(out)

    if differences:
        first = evaluate(u, aux, lam, rho, at=at_start)
    else:
        zeros = jax.eval_shape(evaluate, u, aux, lam, rho)
        empty = tuple(jnp.zeros(z.shape, z.dtype) for z in zeros)
        first = gradients(u, np.ones(n, bool), lam, rho, empty)
    state = jax.jit(_init_state, static_argnums=10)(u, lam, rho, _slack(slack, lam, settings),
                                                    *first, settings)
    trial_of = jax.jit(_trial)
    hist: dict[str, list[Any]] = {"f": [], "kkt": [], "max_violation": [], "best_f": [],
                                  "wall_s": []}

    def record(st: ALState) -> None:
        h = jax.device_get({"f": st.f, "kkt": st.kkt, "best_f": st.best_f,
                            "max_violation": jnp.max(jnp.maximum(0.0, -st.c), axis=-1,
                                                     initial=0.0)})
        for key, val in h.items():
            hist[key].append(np.asarray(val))
        hist["wall_s"].append(time.perf_counter() - t0)

    record(state)
    for it in range(1, settings.max_evals):
        if not np.any(np.asarray(state.stop) == int(Stop.RUNNING)):
            break
        trial = trial_of(state)
        f, c = values(trial, aux)
        value, need = screen(state, f, c, settings)
        need = np.asarray(need)
        fill = (value, jnp.zeros_like(state.grad), f, c, state.jac_f, state.jac_c)
        got = gradients(trial, need, state.lam, state.rho, fill) if need.any() else fill
        # the Armijo decision stands as screened: values, f and c of the trial's forward
        before = state.gradients
        state = accept(state, trial, value, got[1], f, c, got[4], got[5], settings)
        state = dataclasses.replace(state, gradients=before + jnp.asarray(need, jnp.int32))
        record(state)
        if log is not None and it % log_every == 0:
            running = int(np.sum(np.asarray(state.stop) == int(Stop.RUNNING)))
            log(f"eval {it:4d}: running {running}/{n}, "
                f"median kkt {float(np.median(np.asarray(state.kkt))):.3g}, "
                f"{time.perf_counter() - t0:.1f} s")
    out = jax.device_get(state)
    stop = np.asarray(out.stop).copy()
    stop[stop == int(Stop.RUNNING)] = int(Stop.BUDGET)
    best_f = np.asarray(out.best_f)
    return ALResult(
        u=np.asarray(out.u), f=np.asarray(out.f), c=np.asarray(out.c),
        multipliers=np.asarray(out.mu), kkt=np.asarray(out.kkt), best_u=np.asarray(out.best_u),
        best_f=best_f, feasible_found=np.isfinite(best_f),
        iterations=np.asarray(out.iterations), evaluations=np.asarray(out.evaluations),
        gradients=np.asarray(out.gradients), outer=np.asarray(out.outer), stop=stop,
        history={k: np.stack(v) if k != "wall_s" else np.asarray(v) for k, v in hist.items()},
        wall_s=time.perf_counter() - t0,
    )
