"""Independent NumPy/SciPy/sympy reference implementation of the STriDER single-step model.

Public API: :func:`simulate_reference`, :class:`ReferenceResult`, :data:`DEFAULT_PARAMS`,
:func:`energy` (kinetic + gravitational, J) and :func:`spring_energy` (flexure PD spring, J).
Angles in results are absolute, counter-clockwise from the downward vertical (rad).
"""

from strider_jax.reference.equations import DEFAULT_PARAMS, energy, resolve_params, spring_energy
from strider_jax.reference.simulate import (
    MARGIN_KEYS,
    METRIC_KEYS,
    ReferenceResult,
    initial_pose,
    simulate_reference,
)

__all__ = [
    "DEFAULT_PARAMS",
    "MARGIN_KEYS",
    "METRIC_KEYS",
    "ReferenceResult",
    "energy",
    "initial_pose",
    "resolve_params",
    "simulate_reference",
    "spring_energy",
]
