"""The sweep kernel: one jitted, sharded program over fixed-size chunks of designs.

The kernel takes the fixed design (replicated) and a ``(B, K)`` array of swept values
(sharded along ``B`` over a 1-D mesh of local devices with ``jax.shard_map``), sets the
``K`` swept parameters per row (``Design.set``) and runs
:func:`~strider_jax.simulate_step` vmapped over the rows of each device's shard. Each
device stops its early-exit loop once its own rows are done. The batch size ``B`` is the
chunk size rounded up to a multiple of the device count and never changes within a
sweep: short (last, or thinned by invalid designs) chunks are padded with copies of a
valid row, so the kernel compiles once. Here too: the device choice, the chunk size, the
host check of every row against the parameter rules and the padding.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from strider_jax.core.config import Config, Engine
from strider_jax.core.design import Design
from strider_jax.core.params import invalid_rows
from strider_jax.engines import fused
from strider_jax.physics.model import foot_position
from strider_jax.physics.modes import contact_mode, n_blocks
from strider_jax.physics.simulate import simulate_step

__all__ = ["Kernel", "auto_chunk", "invalid_mask", "numpy_design", "padded_values",
           "select_devices"]

# rough device memory per design of the early-exit kernel (state, stages, temporaries) [B]
_BYTES_PER_DESIGN = 16_384


_CPU_CHUNK_PER_DEVICE = 512


_GPU_CHUNK_PER_DEVICE = 2**17


def select_devices(devices: int | Sequence[Any] | None = None) -> tuple[Any, ...]:
    """The local devices to shard over.

    Args:
        devices: None for every local device, a count N for the first N, or the devices.

    Raises:
        ValueError: a count outside ``[1, number of local devices]``.
    """
    local = jax.local_devices()
    if devices is None:
        return tuple(local)
    if isinstance(devices, int):
        if not 1 <= devices <= len(local):
            raise ValueError(f"--devices = {devices} is invalid; this process has "
                             f"{len(local)} local device(s) ({local[0].platform})")
        return tuple(local[:devices])
    return tuple(devices)


def auto_chunk(devices: Sequence[Any], config: Config, trajectories: bool = False,
               n_designs: int | None = None) -> int:
    """A chunk size for ``devices``: a multiple of the device count sized from memory.

    The cap per device is :data:`_CPU_CHUNK_PER_DEVICE` on CPU; on accelerators a quarter
    of device memory at :data:`_BYTES_PER_DESIGN` per design, at most
    :data:`_GPU_CHUNK_PER_DEVICE` (powers of two). Kept trajectories cost
    ``3 * n_samples * 11 * itemsize`` more per design. With ``n_designs`` the chunks are
    evened out (the fewest chunks under the cap, all about the same size), so the padded
    last chunk wastes little.
    """
    n_dev = len(devices)
    itemsize = np.dtype(config.dtype).itemsize
    per_design = _BYTES_PER_DESIGN * itemsize // 8
    if trajectories:
        per_design += (1 + n_blocks(config) * config.block_size) * 11 * itemsize * 3
    dev = devices[0]
    if dev.platform == "cpu":
        budget = 2**30
        cap = _CPU_CHUNK_PER_DEVICE
    else:
        stats = dev.memory_stats() or {}
        budget = int(stats.get("bytes_limit", 16 * 2**30)) // 4
        cap = _GPU_CHUNK_PER_DEVICE
    per_dev = max(1, min(cap, budget // per_design))
    limit = 2 ** int(math.log2(per_dev)) * n_dev
    if not n_designs:
        return limit
    even = -(-n_designs // -(-n_designs // limit))
    return -(-even // n_dev) * n_dev


def numpy_design(design: Design, dtype: Any) -> Design:
    """``design`` with NumPy leaves, floats cast to ``dtype`` (no device work)."""
    return design.astype(dtype, host=True)


def _simulate_row(values: jax.Array, base: Design, names: tuple[str, ...], config: Config,
                  trajectories: bool) -> dict[str, Any]:
    """One design: ``base`` with ``names`` set to ``values`` (K,), simulated."""
    design = base
    for j, name in enumerate(names):
        design = design.set(name, values[j])
    sol = simulate_step(design, config)
    out: dict[str, Any] = {"result": sol.result, "inertia": design.link_inertias()}
    if trajectories:
        traj = sol.trajectory
        out.update(t=traj.t, q=traj.q, qd=traj.qd, valid=traj.valid,
                   foot=jax.vmap(lambda q: foot_position(design, q))(traj.q))
        if contact_mode(config).contact_sample is not None:
            out.update(force=traj.contact_force, phase=traj.contact_phase)
    return out


TRAJECTORY_KEYS = ("t", "q", "qd", "valid", "foot", "force", "phase")
"""Kernel outputs of a kept trajectory (``force`` and ``phase`` in liftoff mode only)."""


@functools.cache
def _kernel_fn(config: Config, names: tuple[str, ...], devices: tuple[Any, ...],
               trajectories: bool) -> tuple[Callable[..., Any], NamedSharding, NamedSharding]:
    mesh = Mesh(np.array(devices), ("d",))
    cfg = config.replace(save_trajectory=True) if trajectories else config
    if cfg.engine in (Engine.FUSED, Engine.KERNEL) and trajectories:  # these need XLA
        cfg = cfg.replace(engine=Engine.XLA)
    row = functools.partial(_simulate_row, names=names, config=cfg, trajectories=trajectories)

    def local(base: Design, values: jax.Array) -> dict[str, Any]:
        return jax.vmap(row, in_axes=(0, None))(values, base)

    # the kernel engine runs outside jit (Kernel.apply); this jitted step is its fallback
    if cfg.resolved_engine(devices[0].platform) in (Engine.FUSED, Engine.KERNEL):
        lanes = fused.default_lanes(devices[0].platform)

        def local(base: Design, values: jax.Array) -> dict[str, Any]:  # noqa: F811
            def design(v: jax.Array) -> Design:
                d = base
                for j, name in enumerate(names):
                    d = d.set(name, v[j])
                return d

            designs = jax.vmap(design)(values)
            result = fused.fused_results(designs, cfg, lanes)[0]
            return {"result": result, "inertia": designs.link_inertias()}

    mapped = jax.shard_map(local, mesh=mesh, in_specs=(P(), P("d")), out_specs=P("d"),
                           check_vma=False)
    return jax.jit(mapped), NamedSharding(mesh, P("d")), NamedSharding(mesh, P())


class Kernel:
    """The compiled sweep step for one Config, swept-name tuple and device set.

    Args:
        config: static settings (``save_trajectory`` is set from ``trajectories``).
        names: the swept parameter names, in the column order of ``values``.
        devices: local devices of the 1-D mesh.
        batch: rows per call; rounded up to a multiple of ``len(devices)``.
        trajectories: also return every design's trajectory and foot path.
    """

    def __init__(self, config: Config, names: Sequence[str], devices: Sequence[Any],
                 batch: int, trajectories: bool = False) -> None:
        self.config = config
        self.names = tuple(names)
        self.devices = tuple(devices)
        self.batch = -(-batch // len(self.devices)) * len(self.devices)
        self.trajectories = trajectories
        self._fn, self._rows, self._replicated = _kernel_fn(config, self.names, self.devices,
                                                            trajectories)
        # the kernel engine (the CPU default): designs built by one jitted call, the step
        # loop in numba (strider_jax.engines.kernel), outside the jitted sweep step
        self._host = (not trajectories and config.resolved_engine(self.devices[0].platform)
                      is Engine.KERNEL)
        self._designs = jax.jit(jax.vmap(functools.partial(_with_values, names=self.names),
                                         in_axes=(None, 0)))

    @property
    def engine(self) -> str:
        """The time loop that runs the batches now: ``kernel`` (numba, on the host), else the
        jitted step's ``fused`` (the fallback of a kernel that cannot compile) or ``xla``
        (trajectories, or where ``auto`` picks it)."""
        if self._host:
            return Engine.KERNEL.value
        resolved = self.config.resolved_engine(self.devices[0].platform)
        fused_step = not self.trajectories and resolved in (Engine.FUSED, Engine.KERNEL)
        return Engine.FUSED.value if fused_step else Engine.XLA.value

    @property
    def compile_count(self) -> int:
        """How many times the kernel's jitted function has compiled in this process.

        Read from the jitted function's cache size (private JAX API); -1 if unavailable.
        """
        fn = self._designs if self._host else self._fn
        size = getattr(fn, "_cache_size", None)
        return int(size()) if callable(size) else -1

    def put_base(self, base: Design) -> Design:
        """The fixed design on every device."""
        return jax.device_put(numpy_design(base, self.config.dtype), self._replicated)

    def __call__(self, base: Design, values: np.ndarray) -> dict[str, Any]:
        """Dispatch one batch (asynchronous).

        Args:
            base: the fixed design from :meth:`put_base`.
            values: swept values, (batch, K) in the config dtype.

        Returns:
            Device arrays: ``result`` (StepResult of (batch,) fields), ``inertia``
            (batch, 4) and, with trajectories, ``t``, ``q``, ``qd``, ``valid``, ``foot``
            (and in liftoff mode ``force``, ``phase``).
        """
        return self.apply(base, self.put_values(values))

    def _check_values(self, values: Any) -> None:
        if np.shape(values) != (self.batch, len(self.names)):
            raise ValueError(f"values of shape {np.shape(values)}; expected "
                             f"({self.batch}, {len(self.names)}), one column for each of "
                             f"{', '.join(self.names)}")

    def put_values(self, values: np.ndarray) -> jax.Array:
        """Swept values (batch, K), sharded over the devices along the batch."""
        self._check_values(values)
        return jax.device_put(values, self._rows)

    def apply(self, base: Design, values: jax.Array) -> dict[str, Any]:
        """The compiled step on device-resident ``base`` and ``values`` (asynchronous; the
        kernel engine runs synchronously, and falls back to this step with one warning
        where it cannot compile)."""
        self._check_values(values)
        if self._host:
            from strider_jax.engines.kernel import KernelUnavailable, simulate_kernel
            from strider_jax.physics.simulate import _warn_fallback

            designs = self._designs(base, values)
            try:
                result = simulate_kernel(designs, self.config)
            except KernelUnavailable as error:
                _warn_fallback(error)
                self._host = False
            else:
                return {"result": result, "inertia": designs.link_inertias()}
        return self._fn(base, values)


def _with_values(base: Design, values: jax.Array, names: tuple[str, ...]) -> Design:
    """``base`` with ``names`` set to ``values`` (K,)."""
    design = base
    for j, name in enumerate(names):
        design = design.set(name, values[j])
    return design


def invalid_mask(columns: Mapping[str, np.ndarray], base: Design
                 ) -> tuple[np.ndarray, dict[str, int]]:
    """Which designs break :func:`~strider_jax.validate_design`'s rules, on the host.

    The rules are :func:`strider_jax.core.params.invalid_rows`'s, with the fixed values from
    ``base``.

    Args:
        columns: swept values ``{name: (R,)}`` over the valid single design ``base``.
        base: the fixed design.

    Returns:
        ``bad`` (R,) bool and the count per violated rule (``"c4 > l4"``, ``"k range"``).
    """
    return invalid_rows(columns, base.get)


def raise_invalid(columns: Mapping[str, np.ndarray], bad: np.ndarray, ids: np.ndarray,
                   base: Design) -> None:
    """Raise for the first invalid design, naming its violated rule and its values."""
    first = int(np.flatnonzero(bad)[0])
    row = {k: np.asarray(v)[first:first + 1] for k, v in columns.items()}
    rule = next(iter(invalid_mask(row, base)[1]))
    detail = ", ".join(f"{k} = {v[0]:g}" for k, v in row.items())
    raise ValueError(f"design {int(ids[first])} is invalid ({rule}): {detail}")


def padded_values(columns: Mapping[str, np.ndarray], names: Sequence[str], rows: np.ndarray,
            batch: int, dtype: Any) -> np.ndarray:
    """The (batch, K) value array of ``rows``, padded with copies of the first row."""
    out = np.empty((batch, len(names)), dtype=dtype)
    for j, name in enumerate(names):
        col = np.asarray(columns[name])[rows]
        out[:len(rows), j] = col
        out[len(rows):, j] = col[0] if len(rows) else 0.0
    return out
