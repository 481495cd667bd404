"""Static simulation settings: everything that sets a shape, a loop length or a code path.

A :class:`Config` is hashable and passed to ``jax.jit`` as a static argument; changing it
recompiles. Swept and differentiated quantities live in :class:`~strider_jax.Design`.
:meth:`Config.to_dict` / :meth:`Config.from_dict` are its one serialisation (manifests,
``refine.json``, the settings a results folder hands to a later run). Importing this module
loads no JAX.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = ["Config", "Contact", "ControlHold", "Engine", "PENETRATION_TOL", "Precision",
           "SETTING_KEYS", "MODEL_KEYS", "model_settings", "plain_numbers", "check_count",
           "is_integer", "is_real"]

SETTING_KEYS: tuple[str, ...] = ("contact", "control_hold", "dt", "t_max", "precision", "engine")
"""The :class:`Config` fields a ``NAME=VALUE`` setting (``--set``, spec and design files)
may give (:mod:`strider_jax.core.settings`)."""

MODEL_KEYS: tuple[str, ...] = tuple(k for k in SETTING_KEYS if k != "engine")
"""The settings that decide a simulated step's numbers (``engine`` only picks the loop that
computes them, and each later run picks its own): what a results folder records for a
later simulation of its designs (a sweep's settings, ``refine.json``)."""


class Contact(enum.Enum):
    """Touchdown rule.

    LENIENT: paper-compatible (the paper's setting, not the default); anything the foot
        does before it first rises above ``arm_height`` is ignored (its dip is reported as
        ``initial_penetration``).
    STRICT: any penetration deeper than ``Config.penetration_tol`` before arming is the
        failure ``immediate_contact``.
    LIFTOFF: the default; physically consistent release (``docs/model.md``, lift-off
        section): the swing foot is held by a unilateral ground contact with Coulomb
        friction ``Design.mu`` (sticking or sliding) until its normal force reaches zero;
        then it flies freely. A return to the ground deeper than ``Config.penetration_tol``
        before arming is ``immediate_contact``; a foot still on the ground at ``t_max`` is
        ``no_liftoff``.
    """

    LENIENT = "lenient"
    STRICT = "strict"
    LIFTOFF = "liftoff"


class ControlHold(enum.Enum):
    """How the controller enters the RK4 step.

    CONTINUOUS: torques evaluated at every RK4 stage (the model's ODE).
    ZOH: torques computed at the start of each ``dt`` step and held (as MuJoCo ``ctrl``).
    """

    CONTINUOUS = "continuous"
    ZOH = "zoh"


class Engine(enum.Enum):
    """Which implementation of the time loop runs a batch (:func:`~strider_jax.simulate`).

    XLA: every design of a batch in one ``vmap``-ped loop that runs until the slowest has
        ended; differentiable, and the reference of agreement.
    FUSED: forward only (:mod:`strider_jax.engines.fused`): a fixed set of lanes, each
        design stopping on its own and a finished lane taking the next design, so a
        batch costs about the sum of its designs' steps. No trajectories, no gradients.
    KERNEL: forward only (:mod:`strider_jax.engines.kernel`): each design's whole step loop
        in one native function, its state in registers (numba: a thread per CPU
        core; with numba-cuda a design's loop in one GPU thread). No trajectories, no gradients;
        where it cannot compile, :func:`~strider_jax.simulate` falls back to XLA with one
        warning.
    AUTO: the fastest measured engine for the backend (KERNEL for a batch; XLA for one
        design, for trajectories, for ``early_exit=False``).
    """

    XLA = "xla"
    FUSED = "fused"
    KERNEL = "kernel"
    AUTO = "auto"


class Precision(enum.Enum):
    """Floating-point precision of the whole simulation."""

    F32 = "f32"
    F64 = "f64"

    @property
    def dtype(self) -> Any:
        """The JAX dtype."""
        import jax.numpy as jnp

        return jnp.float32 if self is Precision.F32 else jnp.float64


PENETRATION_TOL: dict[str, float] = {"f64": 1e-6, "f32": 1e-5}
"""The default ``Config.penetration_tol`` [m] of each precision: above what the precision's
rounding makes of a foot the ground holds at zero (lift-off contact: fp64 1.5e-11 m, fp32
1.5e-6 m; docs/model.md, "Contact modes")."""


@dataclass(frozen=True)
class Config:
    """Static settings of one simulated step.

    Attributes:
        dt: RK4 step [s], in [1e-5, 0.02].
        t_max: end of the simulation window [s], > 0.
        contact: touchdown rule, :class:`Contact`; default ``liftoff`` (the physical
            release; ``lenient`` is the paper-compatible model).
        control_hold: controller timing, :class:`ControlHold`.
        precision: :class:`Precision` (``f64`` needs ``jax_enable_x64``).
        block_size: RK4 steps per block; the loop stops after the first block in which
            every design of a batch has ended.
        early_exit: stop after the block where all designs ended (``lax.while_loop``,
            forward only). False runs every block in a ``lax.scan`` (reverse-mode safe).
        checkpoint: with ``early_exit=False``, rematerialise each block in the backward
            pass (``jax.checkpoint``): memory per design ~ one state per block.
        save_trajectory: also return the state at every step (forces ``early_exit=False``).
        penetration_tol: strict-mode penetration tolerance; in liftoff mode the depth of a
            return to the ground before arming that counts as ``immediate_contact`` [m],
            in [0, 1]; None (default): :data:`PENETRATION_TOL` of the precision (the value
            used: :attr:`resolved_penetration_tol`).
        baumgarte: natural frequency ``omega`` of the critically damped Baumgarte drift
            control of the liftoff contact, ``a_F = a_F^* - 2 omega v_F - omega^2 e_F``
            [1/s], in [0, 0.2/dt] (0 = off).
        switch_steps: spare RK4 steps in liftoff mode; a step that meets a contact switch
            ends at the switch, and a slide near Painleve's singularity takes shorter steps
            (:data:`strider_jax.physics.modes.liftoff.REFINE_MARGIN`), so more steps than
            ``t_max / dt`` may be needed.
        max_speed: any joint speed above this is ``diverged`` [rad/s].
        failure_penalty: cost of a failed design [-].
        engine: time-loop implementation, :class:`Engine` (``auto``: the fastest for the
            backend; see :meth:`resolved_engine`).
    """

    dt: float = 1e-3
    t_max: float = 2.5
    contact: Contact = Contact.LIFTOFF
    control_hold: ControlHold = ControlHold.CONTINUOUS
    precision: Precision = Precision.F64
    block_size: int = 50
    early_exit: bool = True
    checkpoint: bool = True
    save_trajectory: bool = False
    penetration_tol: float | None = None
    baumgarte: float = 20.0
    switch_steps: int = 100
    max_speed: float = 1e3
    failure_penalty: float = 100.0
    engine: Engine = Engine.AUTO

    def __post_init__(self) -> None:
        for name, enum_type in (("contact", Contact), ("control_hold", ControlHold),
                                ("precision", Precision), ("engine", Engine)):
            value = getattr(self, name)
            if not isinstance(value, enum_type):
                try:
                    object.__setattr__(self, name, enum_type(value))
                except ValueError:
                    allowed = "|".join(m.value for m in enum_type)
                    raise ValueError(f"{name} = {value!r} is invalid; allowed: {allowed}") from None
        _check_range("dt", self.dt, 1e-5, 0.02, "s")
        _check_range("t_max", self.t_max, 0.0, 60.0, "s", low_open=True)
        if self.t_max < self.dt:
            raise ValueError(f"t_max = {self.t_max!r} s is shorter than dt = {self.dt!r} s")
        if not (is_integer(self.block_size) and 1 <= self.block_size <= 10_000):
            raise ValueError(
                f"block_size = {self.block_size!r} is invalid; allowed: int in [1, 10000]"
            )
        if self.penetration_tol is not None:
            _check_range("penetration_tol", self.penetration_tol, 0.0, 1.0, "m")
        _check_range("baumgarte", self.baumgarte, 0.0, 0.2 / self.dt, "1/s")
        if not (is_integer(self.switch_steps) and 0 <= self.switch_steps <= 10_000):
            raise ValueError(
                f"switch_steps = {self.switch_steps!r} is invalid; allowed: int in [0, 10000]"
            )
        _check_range("max_speed", self.max_speed, 0.0, math.inf, "rad/s", low_open=True)
        _check_range("failure_penalty", self.failure_penalty, 0.0, 1e12, "-")
        plain_numbers(self)

    @property
    def window_steps(self) -> int:
        """The fewest RK4 steps of ``dt`` that reach ``t_max``; a contact mode may add spare
        steps (:func:`strider_jax.physics.modes.n_steps`). Where ``t_max`` is not a whole
        number of steps the free modes' last step ends after it, and a touchdown after
        ``t_max`` is ``no_touchdown`` (:func:`strider_jax.physics.metrics.step_result`)."""
        return max(1, math.ceil(self.t_max / self.dt - 1e-9))

    @property
    def resolved_penetration_tol(self) -> float:
        """``penetration_tol``, or the precision's default (:data:`PENETRATION_TOL`) [m]."""
        if self.penetration_tol is None:
            return PENETRATION_TOL[self.precision.value]
        return self.penetration_tol

    @property
    def dtype(self) -> Any:
        """Floating dtype of the simulation."""
        return self.precision.dtype

    def resolved_engine(self, platform: str | None = None, batch: int | None = None) -> Engine:
        """The engine that runs a batch of ``batch`` designs on ``platform`` (default: JAX's
        default backend).

        ``auto`` is KERNEL for more than one design on the CPU and on GPUs (measured
        fastest, ``benchmarks/README.md``; where the kernel cannot compile,
        :func:`~strider_jax.simulate` falls back to XLA) and XLA on other backends and for
        a single design; trajectories and ``early_exit=False`` always take XLA.

        Raises:
            ValueError: ``engine = "fused"`` or ``"kernel"`` with ``save_trajectory`` or
                without ``early_exit`` (those engines are forward only and keep no samples).
        """
        if self.engine in (Engine.FUSED, Engine.KERNEL):
            if self.save_trajectory or not self.early_exit:
                raise ValueError(
                    f"engine = '{self.engine.value}' is forward only: it keeps no trajectory "
                    "(save_trajectory) and has no reverse mode (early_exit = False); "
                    "use engine = 'xla' or 'auto'")
            return self.engine
        if self.engine is Engine.XLA or self.save_trajectory or not self.early_exit:
            return Engine.XLA
        if platform is None:
            import jax

            platform = jax.default_backend()
        many = batch is None or batch > 1
        return Engine.KERNEL if platform in ("cpu", "gpu", "cuda") and many else Engine.XLA

    def replace(self, **changes: Any) -> Config:
        """A copy with fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self, keys: Iterable[str] | None = None) -> dict[str, Any]:
        """``{field: value}`` as JSON types (enums as their values), in field order; only
        ``keys`` when given (e.g. :data:`MODEL_KEYS`)."""
        names = [f.name for f in dataclasses.fields(self)] if keys is None else list(keys)
        return {name: getattr(getattr(self, name), "value", getattr(self, name))
                for name in names}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Config:
        """The :class:`Config` of :meth:`to_dict`'s output: every field ``data`` holds
        (other keys are ignored), defaults for the rest; validated."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})

    def check_runtime(self) -> None:
        """Raise if the requested precision is unavailable in this process.

        Raises:
            ValueError: ``precision=f64`` while ``jax_enable_x64`` is off.
        """
        import jax

        if self.precision is Precision.F64 and not jax.config.read("jax_enable_x64"):
            raise ValueError(
                "precision = 'f64' needs 64-bit JAX: call "
                "jax.config.update('jax_enable_x64', True) before any JAX work "
                "(the strider CLI does this), or use precision='f32'"
            )


def model_settings(data: Mapping[str, Any]) -> dict[str, Any]:
    """The :data:`MODEL_KEYS` that ``data`` (a :meth:`Config.to_dict` or flat settings)
    holds, as ``--set`` would give them."""
    return {k: data[k] for k in MODEL_KEYS if k in data}


def plain_numbers(settings: Any) -> None:
    """Set every field of the frozen dataclass ``settings`` annotated ``float`` (or
    ``float | None``) that holds a real number to a Python float, and every one annotated
    ``int`` (or ``int | None``) that holds an integer to a Python int, in place.

    A NumPy scalar compares and hashes equal to the Python number of the same value, so a
    settings object holding one is the same key of every cache and jit keyed on settings,
    though it traces otherwise (a ``numpy.float64`` promotes fp32 arithmetic to fp64 under
    x64): the first one traced would serve both. Call it at the end of ``__post_init__``.
    """
    for field in dataclasses.fields(settings):
        value = getattr(settings, field.name)
        if not is_real(value):
            continue
        if field.type in (float, "float", "float | None"):
            object.__setattr__(settings, field.name, float(value))
        elif field.type in (int, "int", "int | None") and isinstance(value, numbers.Integral):
            object.__setattr__(settings, field.name, int(value))


def is_integer(value: Any) -> bool:
    """An integer (a Python or NumPy one), not a bool: the one rule for a setting that
    counts."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def is_real(value: Any) -> bool:
    """A real number (a Python or NumPy int or float), not a bool: the one rule for a
    numeric setting (its range is checked apart)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def check_count(value: Any, name: str) -> int:
    """``value`` as an int >= 1 (a count: designs, copies, rows).

    Raises:
        ValueError: not an integer (a bool is not), or < 1, naming ``name``.
    """
    if not (is_integer(value) and value >= 1):
        raise ValueError(f"{name} = {value!r} is invalid; allowed: an integer >= 1")
    return int(value)


def _check_range(name: str, value: Any, low: float, high: float, unit: str,
                 low_open: bool = False) -> None:
    ok = is_real(value) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and value <= high
    if not ok:
        lo = "(" if low_open else "["
        raise ValueError(
            f"{name} = {value!r} is invalid; allowed range {lo}{low:g}, {high:g}] {unit}"
        )
