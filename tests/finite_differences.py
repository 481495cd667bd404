"""Shared test check: a reverse-mode gradient against central differences."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pytest


def assert_grad_matches_central_differences(cost: Callable[[jax.Array], jax.Array],
                                            x: jax.Array, names: Sequence[str],
                                            rel: float = 1e-4, step: float = 1e-6) -> None:
    """``jax.grad(cost)(x)`` is finite and each component matches
    ``(cost(x + h e_i) - cost(x - h e_i)) / 2h``, ``h = step max(1, |x_i|)``, to ``rel``."""
    grad = np.asarray(jax.jit(jax.grad(cost))(x))
    assert np.all(np.isfinite(grad))
    f = jax.jit(cost)
    for i, name in enumerate(names):
        h = step * max(1.0, abs(float(x[i])))
        e = jnp.zeros(len(names)).at[i].set(h)
        fd = float((f(x + e) - f(x - e)) / (2 * h))
        assert grad[i] == pytest.approx(fd, rel=rel), name
