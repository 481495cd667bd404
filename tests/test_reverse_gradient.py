"""Reverse-mode gradients of the robust problem through the batch engine
(:mod:`strider_jax.engines.reverse`, issue 27 item 4), against central differences in fp64.

One compiled value-and-gradient program per contact mode serves every check: the rows of a
call are independent starts, so the point and its central-difference neighbours go in one
call, and ``(lam, rho)`` are traced, so the robust cost alone (``lam = 0``, ``rho`` tiny) and
the augmented-Lagrangian merit come from the same program. Lenient contact runs in CI (its
program compiles in seconds); lift-off, the refinement's default, is ``slow``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from strider_jax.core.config import Config
from strider_jax.core.design import make_design, stack_designs
from strider_jax.refine import constrained
from strider_jax.refine.robust import RobustSettings, cached_batch_problem, robust_box
from strider_jax.robust.objective import evaluate_robust
from strider_jax.robust.tolerances import Tolerances

NAMES = ("shank_angle0_deg", "k")
SETTINGS = RobustSettings(samples=2)
TOL = Tolerances()
H = 1e-6  # central-difference step in u (a fraction of the box)


@pytest.mark.parametrize("contact", ["lenient", pytest.param("liftoff", marks=pytest.mark.slow)])
def test_reverse_gradient_of_robust_cost_and_merit_matches_central_differences(contact):
    config = Config(t_max=1.0, contact=contact, early_exit=False)
    box = robust_box(NAMES)
    fun = cached_batch_problem(box, TOL, config, SETTINGS)
    evaluate = constrained.compiled_evaluate(fun, "reverse", True)
    base = make_design({"shank_angle0_deg": -14.5})
    u = np.clip(box.to_unit(box.values(base)), 0.0, 1.0)
    steps = np.concatenate([np.zeros((1, box.size)), H * np.eye(box.size),
                            -H * np.eye(box.size)])
    rows = jnp.asarray(u[None] + steps)
    bases = stack_designs([base] * len(steps)).astype(jnp.float64)
    m = jax.eval_shape(fun, rows, bases)[1].shape[-1]
    for lam, rho in ((0.0, 1e-12), (1.0, 10.0)):  # robust_cost alone, then the merit L
        value, grad, f, c, _, _ = evaluate(rows, bases, jnp.full((len(steps), m), lam),
                                           jnp.full((len(steps),), rho))
        value, grad = np.asarray(value), np.asarray(grad)
        assert np.all(np.isfinite(grad[0]))
        fd = (value[1:1 + box.size] - value[1 + box.size:]) / (2 * H)
        np.testing.assert_allclose(grad[0], fd, rtol=2e-3, atol=1e-3 * np.max(np.abs(fd)))
    # the engine's values are the forward engine's (auto: the kernel engine, to 1e-9 per metric)
    res = evaluate_robust(base, TOL, SETTINGS.samples, SETTINGS.seed,
                          config=config.replace(early_exit=True))
    np.testing.assert_allclose(float(f[0]), float(res.robust_cost[0]), rtol=1e-7)


def test_kernel_differences_match_the_reverse_gradient():
    """``derivatives = "differences"``: forward differences of ``(f, c)`` on the kernel
    engine (:func:`strider_jax.refine.constrained.difference_evaluate`) against the reverse
    pass of the batch engine (lenient contact, the program of the test above)."""
    config = Config(t_max=1.0, contact="lenient", early_exit=False)
    box = robust_box(NAMES)
    fun = cached_batch_problem(box, TOL, config, SETTINGS)
    evaluate = constrained.compiled_evaluate(fun, "reverse", True)
    values = cached_batch_problem(box, TOL, config.replace(early_exit=True, engine="kernel"),
                                  SETTINGS, "forward")
    base = make_design({"shank_angle0_deg": -14.5})
    u = np.clip(box.to_unit(box.values(base)), 0.0, 1.0)
    # the shape of the test above (its compiled program): five points near the design
    rows = jnp.asarray(np.clip(u[None] + np.linspace(-0.02, 0.02, 5)[:, None], 0.0, 1.0))
    bases = stack_designs([base] * 5).astype(jnp.float64)
    m = jax.eval_shape(fun, rows, bases)[1].shape[-1]
    lam, rho = jnp.full((5, m), 1.0), jnp.full((5,), 10.0)
    rev = evaluate(rows, bases, lam, rho)
    fd = constrained.difference_evaluate(values, rows, bases, lam, rho, step=1e-6)
    np.testing.assert_allclose(np.asarray(fd[0]), np.asarray(rev[0]), rtol=1e-7)  # L
    g_rev, g_fd = np.asarray(rev[1]), np.asarray(fd[1])
    assert np.all(np.isfinite(g_fd)) and np.max(np.abs(g_rev)) > 0.0
    np.testing.assert_allclose(g_fd, g_rev, rtol=2e-3, atol=1e-3 * np.max(np.abs(g_rev)))
    assert fd[5].shape == (5, m, box.size)  # the constraints' Jacobian is kept
