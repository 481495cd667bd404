"""The kernel engine (``Config.engine = "kernel"``): one native function runs each design's
whole step loop, on the CPU (numba, a thread per core, 16 designs a thread in SIMD lanes)
and on NVIDIA GPUs (numba-cuda, a design at a time a thread, its state in registers).

The release state comes from the contact mode's JAX ``initial_state`` and the metrics from
the same :func:`~strider_jax.physics.metrics.step_result` as the XLA engine (one jitted, vmapped
call each); only the time loop runs in the kernel, from the scalar equations of
:mod:`strider_jax.engines.kernel.equations`. See :mod:`strider_jax.engines.kernel.engine`.
"""

from strider_jax.engines.kernel.engine import (
    KernelUnavailable,
    kernel_available,
    simulate_kernel,
)

__all__ = ["KernelUnavailable", "kernel_available", "simulate_kernel"]
