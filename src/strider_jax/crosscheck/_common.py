"""Host-side helpers shared by the MuJoCo cross-checks: design values, MJCF numbers,
link inertias, MJX precision scoping and batching of per-design MJX models.

Nothing here is traced; mujoco and MJX are imported inside the functions that need them.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import jax
import numpy as np

from strider_jax.core.config import Precision
from strider_jax.core.design import Design, validate_design

if TYPE_CHECKING:
    import mujoco
    from mujoco import mjx

__all__ = [
    "DesignValues",
    "design_values",
    "release_angles",
    "num",
    "vec",
    "tube_inertia",
    "hermite_root",
    "import_mjx",
    "mjx_precision",
    "BatchedModels",
    "batch_models",
    "model_axes",
    "split_designs",
]

TUBE_RADIUS = 0.02
"""Radius [m] of the thin tube every link is modelled as: axial inertia ``m r^2``."""


@dataclass(frozen=True)
class DesignValues:
    """One design's parameters as host float64 NumPy values.

    Attributes:
        length: link lengths ``l_i``, (4,) [m].
        cg: CG distances ``c_i``, (4,) [m].
        mass: masses ``m_i``, (4,) [kg].
        inertia: resolved inertias about each CG, (4,) [kg m^2].
        design: the validated single :class:`Design` as host NumPy arrays, float64 (the
            host engines evaluate :mod:`strider_jax.physics.control` and
            :mod:`strider_jax.physics.model` on it with ``xp=numpy``).
    """

    length: np.ndarray
    cg: np.ndarray
    mass: np.ndarray
    inertia: np.ndarray
    design: Design

    def scalar(self, name: str) -> float:
        """A flat scalar parameter (``"k"``, ``"g"``, ...) as a Python float."""
        return float(np.asarray(self.design.get(name), dtype=np.float64))


def design_values(design: Design) -> DesignValues:
    """Validate one design on the host and return its values in float64.

    Raises:
        ValueError: a batched design (give one design), or any invalid parameter
            (named, with its allowed range), before any MJCF is generated.
    """
    if design.batch_shape:
        raise ValueError(
            f"MJCF generation needs a single design, got a batch of shape {design.batch_shape}; "
            "index the batch first (jax.tree.map(lambda x: x[i], design))"
        )
    validate_design(design)
    host = jax.tree.map(np.asarray, design)
    as64 = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    return DesignValues(
        length=as64(host.length), cg=as64(host.cg), mass=as64(host.mass),
        inertia=as64(host.link_inertias()),
        design=jax.tree.map(lambda x: x if x.dtype == np.bool_ else as64(x), host),
    )


def split_designs(design: Design) -> list[Design]:
    """The single designs of a design with at most one leading batch axis, as a list."""
    shape = design.batch_shape
    if not shape:
        return [design]
    if len(shape) != 1:
        raise ValueError(f"expected one design or a batch (B,), got batch shape {shape}")
    host = jax.tree.map(np.asarray, design)
    return [jax.tree.map(lambda x, i=i: x[i], host) for i in range(shape[0])]


def release_angles(q0: Any, n: int) -> np.ndarray:
    """Release angles ``q0`` of ``n`` designs as (n, 4) float64: (n, 4), or (4,) for one.

    Raises:
        ValueError: another shape (a transposed (4, n) would scramble the angles, fewer
            rows be read as the last one).
    """
    q0 = np.asarray(q0, dtype=np.float64)
    if q0.shape != (n, 4) and not (n == 1 and q0.shape == (4,)):
        raise ValueError(f"q0 has shape {q0.shape}; expected ({n}, 4), the release angles "
                         "of each design")
    return q0.reshape(n, 4)


def num(x: float) -> str:
    """A float as the shortest text that reads back to the same float64 (MJCF attribute)."""
    return repr(float(x))


def vec(xs: Sequence[float] | np.ndarray) -> str:
    """A vector as an MJCF attribute: space-separated :func:`num` values."""
    return " ".join(num(x) for x in np.ravel(np.asarray(xs, dtype=np.float64)))


def tube_inertia(i_perp: float, mass: float, axis: np.ndarray,
                 lateral: float | None = None) -> np.ndarray:
    """Inertia tensor about the CG of a thin tube along ``axis``, (3, 3) [kg m^2].

    $$I = I_\\perp (E - u u^T) + I_a u u^T,\\quad I_a = \\min(m r^2, I_\\perp),$$

    with ``r`` = :data:`TUBE_RADIUS` and ``u`` the unit axis. If ``lateral`` is given,
    ``I_perp`` is chosen instead so that the inertia about the world y axis (the sagittal
    hinge axis) equals ``lateral``:
    ``I_yy = I_perp (1 - u_y^2) + I_a u_y^2``. ``I_perp`` is the Design's inertia for
    links that lie in the sagittal plane (``u_y = 0``), where both rules agree.

    Args:
        i_perp: inertia about any axis through the CG perpendicular to the tube [kg m^2].
        mass: tube mass [kg].
        axis: tube direction, (3,) (normalised here).
        lateral: required ``I_yy`` [kg m^2], or None.
    """
    u = np.asarray(axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    i_axial = mass * TUBE_RADIUS**2
    if lateral is not None:
        i_axial = min(i_axial, lateral)
        i_perp = (lateral - i_axial * u[1] ** 2) / (1.0 - u[1] ** 2)
    else:
        i_axial = min(i_axial, i_perp)
    outer = np.outer(u, u)
    return i_perp * (np.eye(3) - outer) + i_axial * outer


def unstable(data: Any) -> bool:
    """Whether MuJoCo C found the simulation unstable (a NaN, inf or huge ``qacc``,
    ``qpos`` or ``qvel``: its ``mjWARN_BAD*`` warnings). The models disable MuJoCo's
    auto-reset, which otherwise puts the state back to ``qpos0`` and goes on, so that a
    blow-up reads as the release pose; a rollout stops here, ``diverged``."""
    import mujoco

    return any(data.warning[int(w)].number > 0 for w in (
        mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
        mujoco.mjtWarning.mjWARN_BADQVEL))


def hermite_root(p0: float, v0: float, p1: float, v1: float, h: float) -> float:
    """Step fraction ``s`` in [0, 1] where the cubic Hermite of a height crosses zero.

    The cubic of :mod:`strider_jax.physics.hermite` through ``(p0, v0)`` and ``(p1, v1)`` over a
    step ``h`` [s], solved exactly (``numpy.roots``); the root nearest the linear guess
    ``p0 / (p0 - p1)`` is taken.
    """
    m0, m1 = h * v0, h * v1
    c = (p0, m0, 3.0 * (p1 - p0) - 2.0 * m0 - m1, 2.0 * (p0 - p1) + m0 + m1)
    guess = p0 / (p0 - p1) if p0 != p1 else 1.0
    roots = np.roots([c[3], c[2], c[1], c[0]]) if any(c[1:]) else np.array([])
    real = [r.real for r in roots if abs(r.imag) < 1e-12 and -1e-12 <= r.real <= 1.0 + 1e-12]
    if not real:
        return float(np.clip(guess, 0.0, 1.0))
    return float(np.clip(min(real, key=lambda r: abs(r - guess)), 0.0, 1.0))


def import_mjx() -> Any:
    """``mujoco.mjx``, imported with its import-time notices sent to stderr.

    MJX prints "Failed to import warp ..." on stdout (twice) when the optional Warp backend
    is absent; that would corrupt ``--json`` output, so the first import is redirected,
    and those lines become one note on stderr (the backend is not used here).
    """
    import io
    import sys

    if "mujoco.mjx" not in sys.modules:
        buffer = io.StringIO()
        with contextlib.redirect_stdout(buffer):
            import mujoco.mjx  # noqa: F401
        lines = buffer.getvalue().splitlines()
        rest = [line for line in lines if not line.startswith("Failed to import warp")]
        if len(rest) < len(lines):
            rest.insert(0, "note: MJX's optional Warp backend is not installed (not used here)")
        if rest:
            sys.stderr.write("\n".join(rest) + "\n")
    from mujoco import mjx

    return mjx


@contextlib.contextmanager
def mjx_precision(precision: Precision) -> Iterator[Any]:
    """Run MJX in ``precision``: yields the NumPy float dtype to feed it.

    MJX follows JAX's ``jax_enable_x64`` flag (its model arrays are float64 only when
    the flag is on). ``f64`` therefore needs the flag on (the strider CLI and the tests
    turn it on). ``f32`` under an x64 process would still promote parts of MJX's RK4 to
    float64 (its tableau is a float64 NumPy constant), so the f32 run is scoped with
    ``jax.enable_x64(False)``: a true single-precision run. JAX caches some internal
    jitted helpers across that switch, so the caches are cleared on entry and exit.

    Raises:
        ValueError: ``f64`` while ``jax_enable_x64`` is off.
    """
    want64 = precision is Precision.F64
    have64 = bool(jax.config.read("jax_enable_x64"))
    if want64 and not have64:
        raise ValueError(
            "MJX precision 'f64' needs 64-bit JAX: call "
            "jax.config.update('jax_enable_x64', True) first (the strider CLI does this), "
            "or use precision 'f32'"
        )
    dtype = np.float64 if want64 else np.float32
    if want64 == have64:
        yield dtype
        return
    jax.clear_caches()
    try:
        with jax.enable_x64(False):
            yield dtype
    finally:
        jax.clear_caches()


@dataclass(frozen=True)
class BatchedModels:
    """Per-design MJX models prepared for ``vmap``, grouped by static structure.

    MJX keeps a model's integer and structural fields static; designs whose compiled
    models differ there (e.g. a CG exactly at a joint changes MuJoCo's ``sameframe``
    flags) cannot share one batch, so they form separate groups. Within a group only the
    array fields that differ between designs are stacked (``in_axes`` 0); the rest stay
    shared (``in_axes`` None), which keeps the vmapped program (and its compile time)
    close to a single model's.

    Attributes:
        groups: ``(indices (G,), model, axes)`` per group; ``axes`` holds 0 / None per
            model leaf (``jax.tree.leaves`` order), see :func:`model_axes`.
    """

    groups: tuple[tuple[np.ndarray, mjx.Model, tuple[int | None, ...]], ...]


def model_axes(model: Any, axes: tuple[int | None, ...]) -> Any:
    """The ``vmap`` ``in_axes`` pytree of a batched model from its per-leaf axes."""
    return jax.tree.unflatten(jax.tree.structure(model), axes)


def _share_hfield_bounds(model: Any, reference: Any) -> Any:
    """Give a model without height fields the reference's static ``geom_rbound_hfield``.

    MJX keeps a static copy of the geoms' bounding radii that only sizes height-field
    collision grids; without height fields it is unused, but as static data it would
    split designs of different sizes into separate compiled groups.
    """
    impl = model._impl
    if model.nhfield or not hasattr(impl, "geom_rbound_hfield"):
        return model
    return model.replace(_impl=impl.replace(
        geom_rbound_hfield=reference._impl.geom_rbound_hfield))


def batch_models(models: Sequence[mujoco.MjModel], dtype: Any) -> BatchedModels:
    """Put each compiled model on the device (MJX JAX backend) and batch them.

    Args:
        models: one compiled ``mujoco.MjModel`` per design, same MJCF template.
        dtype: floating dtype of the result (inside :func:`mjx_precision`).
    """
    import jax.numpy as jnp

    mjx = import_mjx()

    def cast(x: Any) -> Any:
        if isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating):
            return x.astype(dtype)
        return x

    puts = [jax.tree.map(cast, mjx.put_model(m, impl="jax")) for m in models]
    puts = [_share_hfield_bounds(mx, puts[0]) for mx in puts]
    by_structure: dict[Any, list[int]] = {}
    for i, mx in enumerate(puts):
        by_structure.setdefault(jax.tree.structure(mx), []).append(i)
    groups = []
    for idx in by_structure.values():
        members = [puts[i] for i in idx]
        treedef = jax.tree.structure(members[0])
        columns = zip(*[jax.tree.leaves(m) for m in members], strict=True)
        leaves, axes = [], []
        for column in columns:
            first = np.asarray(column[0])
            if all(np.array_equal(first, np.asarray(x)) for x in column[1:]):
                leaves.append(column[0])
                axes.append(None)
            else:
                leaves.append(jnp.stack(column))
                axes.append(0)
        groups.append((np.asarray(idx), jax.tree.unflatten(treedef, leaves), tuple(axes)))
    return BatchedModels(groups=tuple(groups))
