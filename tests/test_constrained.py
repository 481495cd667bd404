"""The augmented-Lagrangian box solver (strider_jax.refine.constrained) on analytic problems."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from strider_jax.refine import constrained as C

TIGHT = C.ALSettings(tol=1e-8, max_evals=300)


def _quadratic(u, _):
    """min |u - (0.9, 0.8)|^2 s.t. u0 + u1 <= 1: KKT point (0.55, 0.45), lambda = 0.7."""
    return jnp.sum((u - jnp.array([0.9, 0.8])) ** 2), jnp.array([1.0 - u[0] - u[1]])


@pytest.mark.parametrize("direction", ["quasi_newton", "spg"])
@pytest.mark.parametrize("derivatives", ["reverse", "forward"])
def test_quadratic_with_active_linear_constraint_reaches_known_kkt_point(derivatives, direction):
    starts = jnp.array([[0.0, 0.0], [1.0, 1.0], [0.2, 0.9], [0.6, 0.1]])
    res = C.minimize(_quadratic, starts, settings=TIGHT.replace(derivatives=derivatives,
                                                                direction=direction))
    assert res.stop_labels == ["kkt"] * 4
    np.testing.assert_allclose(res.u, np.tile([0.55, 0.45], (4, 1)), atol=1e-6)
    np.testing.assert_allclose(res.multipliers[:, 0], 0.7, atol=1e-5)
    assert np.all(res.kkt <= 1e-8)
    assert np.all(res.evaluations <= TIGHT.max_evals)
    assert np.all(res.feasible_found)
    np.testing.assert_allclose(res.best_f, 0.35**2 + 0.35**2, atol=1e-4)  # c >= 0 exactly


@pytest.mark.parametrize("direction", ["quasi_newton", "spg"])
@pytest.mark.parametrize("derivatives", ["reverse", "forward"])
def test_infeasible_start_reaches_feasibility_and_the_box_corner_optimum(derivatives, direction):
    """min u0 + u1 s.t. u0^2 + u1^2 >= 1/2 in [0,1]^2: the minimum sits on a bound,
    (0, 1/sqrt 2) or (1/sqrt 2, 0), lambda = 1/sqrt 2; both starts are infeasible."""

    def fun(u, _):
        return u[0] + u[1], jnp.array([u[0] ** 2 + u[1] ** 2 - 0.5])

    starts = jnp.array([[0.1, 0.3], [0.3, 0.1]])
    assert np.all(np.asarray(jax.vmap(fun)(starts, None)[1]) < 0.0)
    res = C.minimize(fun, starts, settings=TIGHT.replace(derivatives=derivatives,
                                                         direction=direction))
    assert res.stop_labels == ["kkt", "kkt"]
    r = 1.0 / np.sqrt(2.0)
    np.testing.assert_allclose(res.u, [[0.0, r], [r, 0.0]], atol=1e-6)
    assert np.all(res.c >= -1e-8)
    np.testing.assert_allclose(res.multipliers[:, 0], r, atol=1e-5)
    # started infeasible, so the first feasible point was reached by the iteration
    assert np.all(res.history["max_violation"][0] > 0.1)
    assert np.all(res.feasible_found)


def test_inactive_constraint_gets_zero_multiplier_and_interior_optimum():
    def fun(u, _):
        return jnp.sum((u - 0.3) ** 2), jnp.array([u[0] - 0.1, 0.9 - u[1]])

    res = C.minimize(fun, jnp.array([[0.8, 0.05]]), settings=TIGHT)
    assert res.stop_labels == ["kkt"]
    np.testing.assert_allclose(res.u, [[0.3, 0.3]], atol=1e-6)
    np.testing.assert_allclose(res.multipliers, 0.0, atol=1e-9)


@pytest.mark.parametrize("lam", [0.0, 0.4, 2.0])
def test_al_gradient_matches_central_differences(lam):
    """grad_u L_rho at points where the constraint is active, slack and violated."""

    def lagrangian(u):
        f, c = _quadratic(u, None)
        c = jnp.concatenate([c, jnp.array([u[0] ** 2 - 0.2])])
        return C.al_value(f, c, jnp.array([lam, 0.5 * lam]), jnp.asarray(7.0))

    grad = jax.grad(lagrangian)
    h = 1e-6
    for point in ([0.55, 0.4501], [0.55, 0.4499], [0.2, 0.3], [0.9, 0.7], [0.46, 0.1]):
        u = jnp.asarray(point)
        fd = np.array([(lagrangian(u + h * e) - lagrangian(u - h * e)) / (2 * h)
                       for e in np.eye(2)])
        np.testing.assert_allclose(grad(u), fd, rtol=1e-6, atol=1e-8)


def test_per_start_stop_reasons_budget_and_nonfinite():
    def fun(u, bad):
        f = jnp.sum((u - 0.9) ** 2) + jnp.where(bad > 0, jnp.nan, 0.0)
        return f, jnp.array([1.0 - u[0] - u[1]])

    settings = C.ALSettings(tol=1e-12, max_evals=6)
    res = C.minimize(fun, jnp.array([[0.0, 0.0], [0.1, 0.1]]), jnp.array([0.0, 1.0]), settings)
    assert res.stop_labels == ["budget", "nonfinite"]
    assert res.evaluations[0] == 6
    assert res.evaluations[1] == 1


def test_settings_reject_bad_values():
    with pytest.raises(ValueError, match="max_evals"):
        C.ALSettings(max_evals=0)
    with pytest.raises(ValueError, match="tau"):
        C.ALSettings(tau=1.5)
    with pytest.raises(ValueError, match="tol"):
        C.ALSettings(tol=-1.0)
    with pytest.raises(ValueError, match="derivatives"):
        C.ALSettings(derivatives="sideways")
    with pytest.raises(ValueError, match="direction"):
        C.ALSettings(direction="newtonian")
    with pytest.raises(ValueError, match="max_step"):
        C.ALSettings(max_step=0.0)


def test_forward_and_reverse_evaluations_agree():
    """The two derivative modes give the same L and grad L (constraints active and slack)."""

    def fun(u, _):
        return jnp.sum(jnp.sin(3 * u)), jnp.array([u[0] ** 2 - 0.2, 1.0 - u[0] - u[1], u[1]])

    u = jnp.array([[0.3, 0.6], [0.9, 0.05]])
    lam = jnp.array([[0.5, 1.0, 0.0], [2.0, 0.0, 0.3]])
    rho = jnp.array([3.0, 10.0])
    rev = C.compiled_evaluate(fun, "reverse")(u, None, lam, rho)
    fwd = C.compiled_evaluate(fun, "forward")(u, None, lam, rho)
    for a, b in zip(rev[:4], fwd[:4], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def _rosenbrock_in_a_ball(u, _):
    """6-D Rosenbrock on x = 2u - 1/2 with the ball constraint mean(x^2) <= 1.2 (slack at the
    minimum x = 1): curved, badly scaled valley; f* = 0 at u = 3/4."""
    x = 2.0 * u - 0.5
    f = jnp.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2)
    return f, jnp.array([1.2 - jnp.mean(x**2)])


def _ill_conditioned(u, _):
    """Weights 1..1000 and two active linear constraints: u0 <= 0.5, u1 + u2 <= 1.3."""
    w = jnp.logspace(0.0, 3.0, 6)
    return jnp.sum(w * (u - 0.7) ** 2), jnp.stack([0.5 - u[0], 1.3 - u[1] - u[2]])


@pytest.mark.parametrize("derivatives", ["forward", "reverse"])
@pytest.mark.parametrize("fun", [_rosenbrock_in_a_ball, _ill_conditioned])
def test_quasi_newton_needs_several_times_fewer_evaluations_than_spg(fun, derivatives):
    """Both reach the same KKT point; the projected quasi-Newton directions in at most a
    third of the evaluations (measured: 50 against >= 320 median)."""
    u0 = jnp.asarray(np.random.default_rng(0).uniform(size=(6, 6)))
    runs = {d: C.minimize(fun, u0, settings=C.ALSettings(tol=1e-6, max_evals=400,
                                                         direction=d, derivatives=derivatives))
            for d in ("quasi_newton", "spg")}
    qn, spg = runs["quasi_newton"], runs["spg"]
    assert qn.stop_labels == ["kkt"] * 6
    assert np.all(qn.kkt <= 1e-6)
    assert np.all(qn.c >= -1e-6)
    assert np.median(qn.evaluations) * 3 <= np.median(spg.evaluations)
    assert np.all(qn.evaluations <= 150)
    if fun is _rosenbrock_in_a_ball:
        np.testing.assert_allclose(qn.u, 0.75, atol=1e-4)
    else:
        ref = np.array([0.5, 0.65, 0.65, 0.7, 0.7, 0.7])  # KKT point by hand (w1 = w2 splits)
        w = np.logspace(0.0, 3.0, 6)
        # u1 + u2 = 1.3 with w1 (u1 - .7) = w2 (u2 - .7): solve exactly
        u1 = (1.3 - 0.7 - 0.7) * w[2] / (w[1] + w[2]) + 0.7
        ref[1], ref[2] = u1, 1.3 - u1
        np.testing.assert_allclose(qn.u, np.tile(ref, (6, 1)), atol=1e-5)


def test_bfgs_update_keeps_the_matrix_positive_definite_and_meets_the_secant_condition():
    """Damped BFGS: B_+ s = y when s.y is large enough; B_+ positive definite even for
    s.y < 0 (the damped y replaces y)."""
    rng = np.random.default_rng(1)
    b = jnp.asarray(np.eye(4)[None].repeat(3, 0) * np.array([1.0, 2.0, 0.5])[:, None, None])
    s = jnp.asarray(rng.normal(size=(3, 4)))
    y = jnp.asarray(np.stack([2.0 * np.asarray(s[0]), -np.asarray(s[1]), rng.normal(size=4)]))
    new = np.asarray(C._bfgs(b, s, y, jnp.array([False, False, False])))
    np.testing.assert_allclose(new[0] @ np.asarray(s[0]), np.asarray(y[0]), rtol=1e-12)
    for m in new:
        assert np.all(np.linalg.eigvalsh(0.5 * (m + m.T)) > 0.0)


def test_best_point_slack_and_inner_step_limit():
    """``slack`` widens only the best-point test: a start 0.05 inside a 0.1 slack counts as
    feasible, with the default (tol) it does not; ``inner_max`` forces outer updates."""

    def fun(u, _):
        return jnp.sum((u - 0.2) ** 2), jnp.array([u[0] - 0.5])

    u0 = jnp.array([[0.45, 0.3]])
    one = C.ALSettings(max_evals=1)
    assert not C.minimize(fun, u0, settings=one).feasible_found[0]
    wide = C.minimize(fun, u0, settings=one, slack=jnp.array([0.1]))
    assert wide.feasible_found[0]
    np.testing.assert_allclose(wide.best_u, u0)
    with pytest.raises(ValueError, match="slack"):
        C.minimize(fun, u0, settings=one, slack=jnp.array([-1.0]))
    few = C.minimize(fun, u0, settings=C.ALSettings(max_evals=40, inner_max=1, tol=1e-12))
    many = C.minimize(fun, u0, settings=C.ALSettings(max_evals=40, inner_max=1000, tol=1e-12,
                                                     eps0=1e-12))
    assert few.outer[0] > many.outer[0]
    assert few.outer[0] >= 5


def test_a_rejected_trial_evaluates_no_gradient():
    """Line-search trials are value-only (``minimize``): only an accepted trial (or a
    refresh) gets a gradient. The gradient program's calls are counted on the host (one
    row per call, ``chunk = 1``); the values come from a separate function. Trials past
    ``u_0 = 0.7``, where the model breaks down (NaN), are rejected."""
    calls = []

    def values(u, _):  # batched
        f = jnp.sum((u - 0.9) ** 2, axis=-1) + jnp.where(u[:, 0] > 0.7, jnp.nan, 0.0)
        return f, (1.0 - u[:, 0] - u[:, 1])[:, None]

    def fun(u, aux):
        jax.debug.callback(lambda x: calls.append(x.shape[0]), u)
        return values(u, aux)

    settings = C.ALSettings(tol=1e-12, max_evals=25, chunk=1, derivatives="reverse")
    res = C.minimize(fun, jnp.array([[0.1, 0.1], [0.6, 0.0]]), settings=settings,
                     batched=True, values=jax.jit(values))
    assert calls and set(calls) == {1}
    assert len(calls) == int(res.gradients.sum())
    np.testing.assert_array_equal(res.gradients, 1 + res.iterations)
    assert np.all(res.evaluations > res.gradients), "some trials must have been rejected"
    np.testing.assert_allclose(res.u[0], 0.5, atol=1e-3)


def test_forward_differences_reach_the_quadratic_kkt_point():
    """``derivatives = "differences"`` (the Jacobian from ``P + 1`` forwards, as on the
    kernel engine): the same KKT point, to the differences' ``O(h)`` error."""
    starts = jnp.array([[0.0, 0.0], [1.0, 1.0], [0.2, 0.9], [0.6, 0.1]])
    res = C.minimize(_quadratic, starts, settings=TIGHT.replace(derivatives="differences",
                                                                tol=1e-5))
    assert res.stop_labels == ["kkt"] * 4
    np.testing.assert_allclose(res.u, np.tile([0.55, 0.45], (4, 1)), atol=1e-4)
    np.testing.assert_allclose(res.multipliers[:, 0], 0.7, atol=1e-3)
    with pytest.raises(ValueError, match="fd_step"):
        C.ALSettings(derivatives="differences", fd_step=0.0)


def test_differences_of_the_starts_in_need_only():
    """``need``: the starts in need get the same differences as in a call for all; the
    others zero derivatives and their own (f, c), and ``values`` sees only the needed
    points."""
    values = jax.jit(jax.vmap(_quadratic))
    seen = []

    def counted(u, aux):
        seen.append(np.shape(u)[0])
        return values(u, aux)

    u = jnp.array([[0.1, 0.2], [0.5, 0.4], [0.9, 0.3], [0.3, 0.7]])
    lam, rho = jnp.full((4, 1), 0.5), jnp.full((4,), 10.0)
    at = values(u, None)
    full = C.difference_evaluate(values, u, None, lam, rho, at=at)
    need = np.array([True, False, True, False])
    part = C.difference_evaluate(counted, u, None, lam, rho, at=at, need=need)
    assert seen == [2 * 2]  # two starts x P = 2 neighbours
    for a, b in zip(full, part, strict=True):
        np.testing.assert_array_equal(np.asarray(b)[need], np.asarray(a)[need])
    np.testing.assert_array_equal(np.asarray(part[4])[~need], 0.0)  # jac_f
    np.testing.assert_array_equal(np.asarray(part[2]), np.asarray(at[0]))
    with pytest.raises(ValueError, match="need requires at"):
        C.difference_evaluate(values, u, None, lam, rho, need=need)
