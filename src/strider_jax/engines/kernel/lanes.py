"""The kernel on the CPU with designs in SIMD lanes: :data:`LANES` designs step in lockstep,
their RK4 stages in loops that LLVM vectorises. Shown here for lift-off; the free modes
(:func:`run_free_lanes`) are the same loop with their own start, stages and finish.

The scalar kernel (:func:`~strider_jax.engines.kernel.equations.run_liftoff`) keeps one
design in a thread's registers and runs at the scalar units' limit; the arithmetic of a
step is the same for every design, so the vector units can do it for :data:`LANES` designs
at once. Each step of a thread's lanes is

1. per lane (scalar): :func:`~strider_jax.engines.kernel.equations.liftoff_start` (step
   size, held forces, libm ``sincos`` at the step's start), into the lane table;
2. all lanes at once (vectorised loops): the RK4 stages, the end point's and the midpoint's
   dynamics of :func:`~strider_jax.engines.kernel.equations.liftoff_stages`, with the
   branch-free angle sum (:func:`~strider_jax.engines.kernel.equations.trig_series`);
3. per lane (scalar): :func:`~strider_jax.engines.kernel.equations.liftoff_finish` (the
   finite check, the switches, the outcome, the statistics).

A lane whose design has ended takes the next design of the thread's slice, so the lanes stay
full. A lane whose step moves an angle beyond
:data:`~strider_jax.engines.kernel.equations.NEAR_ANGLE`
(:func:`~strider_jax.engines.kernel.equations.far_from`, where the scalar code takes libm)
stops at that step's start and is handed off: the scalar kernel goes on from there
(:func:`~strider_jax.engines.kernel.cpu.run_cpu`). Same operations in the same order as
the scalar kernel, with no fast-math and no FMA contraction: the final states equal the
scalar kernel's bit for bit (``tests/test_kernel.py``).

What makes LLVM vectorise step 2, all confined to this module:

- the dynamics (:func:`~strider_jax.engines.kernel.equations.liftoff_dynamics_cs`,
  :func:`~strider_jax.engines.kernel.equations.free_dynamics_cs`) are compiled inlined into
  the loop at numba's level (a copy registered with ``inline="always"``:
  :func:`_inline_copy`); numba otherwise links it after its loop vectoriser has run;
- the lane table is flat, ``row * LANES + lane``, with unsigned indices (no wrap-around
  select, so the loads stay affine in the lane) and constant rows, and each block of outputs
  is its own array, so that LLVM's run-time alias checks stay few; their limit
  (``-runtime-memory-check-threshold``, 8 by default) is raised all the same
  (:func:`_allow_alias_checks`).

And what makes steps 1 and 3 fast: while the finish and the lane loop compile, LLVM inlines
nearly everything into them (:class:`_InlineDeep`), so no tuple goes through memory.
"""

from __future__ import annotations

import types

import llvmlite.binding as _llvm
import numpy as np
from numba import njit
from numba.core import event
from numba.extending import register_jitable

from strider_jax.engines.kernel import equations as eq
from strider_jax.engines.kernel._cache import CACHE, jitable_variant
from strider_jax.engines.kernel.constants import N_PARAMS

__all__ = ["LANES", "run_free_lanes_rows", "run_liftoff_lanes_rows"]

LANES = 16
"""Designs stepping in lockstep per thread (one AVX-512 register of fp32, two of fp64)."""


def _inline_copy(fn: types.FunctionType) -> types.FunctionType:
    """A copy of the equation ``fn`` registered with ``inline="always"`` (the same source
    and globals, compiled inlined where it is called)."""
    copy = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__, fn.__defaults__,
                              fn.__closure__)
    return register_jitable(inline="always")(copy)


def _allow_alias_checks() -> None:
    """Let LLVM's loop vectoriser check as many pointer pairs at run time as the stage loop
    needs (a process-wide LLVM option; it only lets more loops vectorise)."""
    _llvm.set_option("", "--runtime-memory-check-threshold=512")
    _llvm.set_option("", "--vectorize-memory-check-threshold=4096")


_allow_alias_checks()


class _InlineDeep(event.Listener):
    """While the functions of :data:`INLINE_DEEP` compile, LLVM's inliner takes nearly
    everything (``-inline-threshold`` :data:`DEEP_INLINE_THRESHOLD`): the scalar finish and
    the lane loop then run as one function each, with no tuples passed through memory
    (measured: f32 lift-off 7.8e3 -> 1.33e4 designs/s on 2 cores). Everywhere else, and for
    their callees compiled before them, LLVM keeps its ``-O3`` threshold (compile time)."""

    def __init__(self) -> None:
        self.depth = 0

    @staticmethod
    def _deep(ev: event.Event) -> bool:
        fn = getattr(ev.data.get("dispatcher"), "py_func", None)
        return getattr(fn, "__name__", "") in INLINE_DEEP

    def on_start(self, ev: event.Event) -> None:
        if self._deep(ev):
            self.depth += 1
            _llvm.set_option("", f"--inline-threshold={DEEP_INLINE_THRESHOLD}")

    def on_end(self, ev: event.Event) -> None:
        if self._deep(ev):
            self.depth -= 1
            if self.depth == 0:
                _llvm.set_option("", f"--inline-threshold={O3_INLINE_THRESHOLD}")


INLINE_DEEP = ("liftoff_finish", "free_finish", "run_lanes")
DEEP_INLINE_THRESHOLD = 20000
O3_INLINE_THRESHOLD = 250
"""LLVM's ``-O3`` inline threshold (``InlineConstants::OptAggressiveThreshold``)."""
event.register("numba:compile", _InlineDeep())

_dynamics = _inline_copy(eq.liftoff_dynamics_cs)
_free_dynamics = _inline_copy(eq.free_dynamics_cs)

_U = np.uint64
"""Lane-table indices are unsigned: numba adds no wrap-around select, so that the loads
stay affine in the lane (which the vectoriser needs)."""

# rows of the lane table X (rows x LANES, flat): the step's start, the point the dynamics
# are evaluated at, whether a point was far from the start (a hand-off), the end point
_P, _Y0, _C0, _S0, _Q, _H, _PHASE, _ANCHOR = 0, 34, 44, 48, 52, 56, 57, 58
_YIN, _FAR, _Y1, _X_ROWS = 59, 69, 70, 80
# rows of a block of the dynamics table E (one block each: the start's f, the RK4 stages
# e2..e4, the end point e1, the midpoint): f (10), signals (3), a_x, stick force (2),
# phase, margin, consistent, c (4), s (4)
_F, _SIG, _AX, _STICK, _PH, _MARGIN, _OK, _C, _S, _E_ROWS = 0, 10, 13, 14, 16, 17, 18, 19, 23, 27
_E0, _E2, _E3, _E4, _E1, _EM, _BLOCKS = 0, 1, 2, 3, 4, 5, 6


@register_jitable
def _col4(A, r, i):
    return (A[_U(r * LANES + i)], A[_U((r + 1) * LANES + i)], A[_U((r + 2) * LANES + i)],
            A[_U((r + 3) * LANES + i)])


@register_jitable
def _col10(A, r, i):
    return (A[_U(r * LANES + i)], A[_U((r + 1) * LANES + i)], A[_U((r + 2) * LANES + i)],
            A[_U((r + 3) * LANES + i)], A[_U((r + 4) * LANES + i)],
            A[_U((r + 5) * LANES + i)], A[_U((r + 6) * LANES + i)],
            A[_U((r + 7) * LANES + i)], A[_U((r + 8) * LANES + i)],
            A[_U((r + 9) * LANES + i)])


@register_jitable
def _put4(A, r, i, v):
    A[_U(r * LANES + i)], A[_U((r + 1) * LANES + i)] = v[0], v[1]
    A[_U((r + 2) * LANES + i)], A[_U((r + 3) * LANES + i)] = v[2], v[3]


@register_jitable
def _put10(A, r, i, v):
    _put4(A, r, i, (v[0], v[1], v[2], v[3]))
    _put4(A, r + 4, i, (v[4], v[5], v[6], v[7]))
    A[_U((r + 8) * LANES + i)], A[_U((r + 9) * LANES + i)] = v[8], v[9]


@register_jitable
def _design(X, i):
    return (X[_U(i)], X[_U(LANES + i)], X[_U(2 * LANES + i)], X[_U(3 * LANES + i)],
            X[_U(4 * LANES + i)], X[_U(5 * LANES + i)], X[_U(6 * LANES + i)],
            X[_U(7 * LANES + i)], X[_U(8 * LANES + i)], X[_U(9 * LANES + i)],
            X[_U(10 * LANES + i)], X[_U(11 * LANES + i)], X[_U(12 * LANES + i)],
            X[_U(13 * LANES + i)], X[_U(14 * LANES + i)], X[_U(15 * LANES + i)],
            X[_U(16 * LANES + i)], X[_U(17 * LANES + i)], X[_U(18 * LANES + i)],
            X[_U(19 * LANES + i)], X[_U(20 * LANES + i)], X[_U(21 * LANES + i)],
            X[_U(22 * LANES + i)], X[_U(23 * LANES + i)], X[_U(24 * LANES + i)],
            X[_U(25 * LANES + i)], X[_U(26 * LANES + i)], X[_U(27 * LANES + i)],
            X[_U(28 * LANES + i)], X[_U(29 * LANES + i)], X[_U(30 * LANES + i)],
            X[_U(31 * LANES + i)], X[_U(32 * LANES + i)], X[_U(33 * LANES + i)])


@register_jitable
def _point(X, i, T):
    """Lane ``i``'s point ``X[_YIN]`` and its ``(c, s)`` by the angle sum from the step's start
    (:func:`~strider_jax.engines.kernel.equations.trig_series`); marks the lane far where
    the point is :func:`~strider_jax.engines.kernel.equations.far_from` the start."""
    y0, y = _col10(X, _Y0, i), _col10(X, _YIN, i)
    c, s = eq.trig_series(_col4(X, _C0, i), _col4(X, _S0, i), y0, y, T)
    far = eq.far_from(y0, y, T) | (X[_U(_FAR * LANES + i)] != T(0.0))
    X[_U(_FAR * LANES + i)] = T(1.0) if far else T(0.0)
    return y, c, s


@register_jitable
def _dynamics_lanes(X, O, held, cfg, T):
    """:func:`~strider_jax.engines.kernel.equations.liftoff_dynamics_cs` of every lane at
    its point (:func:`_point`), into the block ``O`` (a vectorised loop)."""
    for i in range(LANES):
        y, c, s = _point(X, i, T)
        e = _dynamics(_design(X, i), cfg, y, c, s, int(X[_U(_PHASE * LANES + i)]),
                      X[_U(_ANCHOR * LANES + i)], _col4(X, _Q, i), held, False, False, T)
        _put10(O, _F, i, e[0])
        O[_U(_SIG * LANES + i)], O[_U((_SIG + 1) * LANES + i)] = e[1][0], e[1][1]
        O[_U((_SIG + 2) * LANES + i)], O[_U(_AX * LANES + i)] = e[1][2], e[2]
        O[_U(_STICK * LANES + i)], O[_U((_STICK + 1) * LANES + i)] = e[3]
        O[_U(_PH * LANES + i)], O[_U(_MARGIN * LANES + i)] = T(e[4]), e[5]
        O[_U(_OK * LANES + i)] = T(1.0) if e[6] else T(0.0)
        _put4(O, _C, i, c)
        _put4(O, _S, i, s)


@register_jitable
def _free_dynamics_lanes(X, O, held, cfg, T):
    """:func:`~strider_jax.engines.kernel.equations.free_dynamics_cs` of every lane at its
    point (:func:`_point`), into the block ``O`` (rates, c, s; a vectorised loop; ``cfg``
    unused, the signature of :func:`_dynamics_lanes`)."""
    for i in range(LANES):
        y, c, s = _point(X, i, T)
        _put10(O, _F, i, _free_dynamics(_design(X, i), y, c, s, _col4(X, _Q, i), held, T))
        _put4(O, _C, i, c)
        _put4(O, _S, i, s)


@register_jitable
def _stage_point(X, a, K, T):
    """``X[_YIN] = y0 + a h f`` for every lane, ``f`` the rates of block ``K``."""
    for i in range(LANES):
        _put10(X, _YIN, i, eq.axpy10(_col10(X, _Y0, i), a * X[_U(_H * LANES + i)],
                                     _col10(K, _F, i)))


@register_jitable
def _end_point(X, E, T):
    """``X[_Y1] = X[_YIN]`` = the RK4 combination of the stages, for every lane."""
    for i in range(LANES):
        y1 = eq.rk4_combine(_col10(X, _Y0, i), _col10(E[_E0], _F, i), _col10(E[_E2], _F, i),
                          _col10(E[_E3], _F, i), _col10(E[_E4], _F, i),
                          X[_U(_H * LANES + i)], T)
        _put10(X, _Y1, i, y1)
        _put10(X, _YIN, i, y1)


@register_jitable
def _midpoint(X, E, T):
    """``X[_YIN]`` = the Hermite midpoint of the step, for every lane."""
    for i in range(LANES):
        _put10(X, _YIN, i, eq.interpolate10(_col10(X, _Y0, i), _col10(E[_E0], _F, i),
                                          _col10(X, _Y1, i), _col10(E[_E1], _F, i),
                                          T(0.5), X[_U(_H * LANES + i)], T))


@register_jitable
def _any_in_contact(X, T):
    """Whether a lane's phase (``X[_PHASE]``) is not FREE (an idle lane's counts too)."""
    contact = False
    for i in range(LANES):
        contact |= X[_U(_PHASE * LANES + i)] != T(eq.FREE)
    return contact


def _rk4_lanes(dynamics_lanes, midpoint, family):  # noqa: ANN001, ANN202
    """The RK4 stages of every lane at once, from the start rows of ``X`` to the blocks of
    ``E`` (vectorised loops), with the mode's ``dynamics_lanes``; ``midpoint``: also the
    dynamics at the step's Hermite midpoint (block ``_EM``, lift-off's contact signals),
    where a lane is in contact (the finish reads them nowhere else, as
    :func:`~strider_jax.engines.kernel.equations.liftoff_stages` computes them);
    ``family`` names the body
    (:func:`~strider_jax.engines.kernel._cache.jitable_variant`)."""

    def stages(X, E, cfg, T):
        zoh = cfg[9] != 0
        for i in range(LANES):
            X[_U(_FAR * LANES + i)] = T(0.0)
        _stage_point(X, T(0.5), E[_E0], T)
        dynamics_lanes(X, E[_E2], zoh, cfg, T)
        _stage_point(X, T(0.5), E[_E2], T)
        dynamics_lanes(X, E[_E3], zoh, cfg, T)
        _stage_point(X, T(1.0), E[_E3], T)
        dynamics_lanes(X, E[_E4], zoh, cfg, T)
        _end_point(X, E, T)
        dynamics_lanes(X, E[_E1], False, cfg, T)
        if midpoint and _any_in_contact(X, T):
            _midpoint(X, E, T)
            dynamics_lanes(X, E[_EM], zoh, cfg, T)

    return jitable_variant(stages, family)


_stages = _rk4_lanes(_dynamics_lanes, True, "liftoff")
""":func:`~strider_jax.engines.kernel.equations.liftoff_stages` for every lane at once."""
_free_stages = _rk4_lanes(_free_dynamics_lanes, False, "free")
""":func:`~strider_jax.engines.kernel.equations.free_stages` for every lane at once."""


@register_jitable
def _put_start(X, E, j, state, h, Q, c0, s0):
    _put10(X, _Y0, j, state[0])
    _put10(E[_E0], _F, j, state[1])
    _put4(X, _C0, j, c0)
    _put4(X, _S0, j, s0)
    _put4(X, _Q, j, Q)
    X[_U(_H * LANES + j)] = h


@register_jitable
def _free_start(p, X, E, j, state, cfg, T):
    """Step 1 of a free mode for lane ``j``: its start rows."""
    h, Q, c0, s0 = eq.free_start(p, cfg, state, T)
    _put_start(X, E, j, state, h, Q, c0, s0)


@register_jitable
def _free_finish(p, X, E, j, state, cfg, T):
    """Step 3 of a free mode for lane ``j`` (not far): the lane's new state."""
    B = E[_E1]
    return eq.free_finish(p, cfg, state, X[_U(_H * LANES + j)], _col4(X, _C0, j),
                          _col4(X, _S0, j), _col10(X, _Y1, j), _col4(B, _C, j),
                          _col4(B, _S, j), _col10(B, _F, j), T)


@register_jitable
def _start(p, X, E, j, state, cfg, T):
    """Step 1 for lane ``j``: its start rows."""
    h, Q, c0, s0 = eq.liftoff_start(p, cfg, state, T)
    _put_start(X, E, j, state, h, Q, c0, s0)
    X[_U(_PHASE * LANES + j)] = T(state[11][0])
    X[_U(_ANCHOR * LANES + j)] = state[11][1]


@register_jitable
def _finish(p, X, E, j, state, cfg, T):
    """Step 3 for lane ``j`` (not far): the lane's new state."""
    B, M = E[_E1], E[_EM]
    ok = ((E[_E2][_U(_OK * LANES + j)] != T(0.0)) and (E[_E3][_U(_OK * LANES + j)] != T(0.0))
          and (E[_E4][_U(_OK * LANES + j)] != T(0.0)))
    e1 = (_col10(B, _F, j), (B[_U(_SIG * LANES + j)], B[_U((_SIG + 1) * LANES + j)],
                             B[_U((_SIG + 2) * LANES + j)]),
          B[_U(_AX * LANES + j)], (B[_U(_STICK * LANES + j)], B[_U((_STICK + 1) * LANES + j)]),
          int(B[_U(_PH * LANES + j)]), B[_U(_MARGIN * LANES + j)],
          B[_U(_OK * LANES + j)] != T(0.0))
    sig_mid = (M[_U(_SIG * LANES + j)], M[_U((_SIG + 1) * LANES + j)],
               M[_U((_SIG + 2) * LANES + j)])
    return eq.liftoff_finish(p, cfg, state, X[_U(_H * LANES + j)], _col4(X, _Q, j),
                             _col4(X, _C0, j), _col4(X, _S0, j), ok, _col10(X, _Y1, j),
                             _col4(B, _C, j), _col4(B, _S, j), e1, sig_mid, T)


@register_jitable
def _running(state, cfg):
    return state[6] == eq.RUNNING and state[3] < cfg[7]


@register_jitable
def _take(P, S, X, L, lane, j, nxt, hi, cfg, T):
    """Put the next running design of ``nxt..hi-1`` into lane ``j`` (none left: the lane
    idles, ``lane[j] = -1``); returns the new ``nxt``. A design that is not running (it
    ended at its release) stays as it is in ``S``."""
    lane[j] = -1
    while nxt < hi:
        d = nxt
        nxt += 1
        state = eq.read_state(S, d)
        if _running(state, cfg):
            lane[j] = d
            eq.write_state(L, j, state, T)
            for k in range(N_PARAMS):
                X[_U((_P + k) * LANES + j)] = P[d, k]
            break
    return nxt


def _lanes_loop(start, stages, finish, family):  # noqa: ANN001, ANN202
    """The lanes' loop over a thread's designs for one mode ``family``, from its per-lane
    ``start``, all-lane ``stages`` and per-lane ``finish``; ``family`` names the body
    (:func:`~strider_jax.engines.kernel._cache.jitable_variant`)."""

    def run_lanes(P, S, handoff, lo, hi, cfg, T):
        """Run designs ``lo..hi-1`` from their release states ``S[i]`` to their ends,
        :data:`LANES` at a time, writing the final states to ``S`` (as the scalar kernel's
        loop for each). A design whose step moves an angle beyond
        :data:`~strider_jax.engines.kernel.equations.NEAR_ANGLE` (where the scalar code takes
        libm) stops at that step's start with ``handoff[i] = 1``, for the scalar kernel to
        go on from there."""
        X = np.zeros(_X_ROWS * LANES, P.dtype)
        E = np.zeros((_BLOCKS, _E_ROWS * LANES), P.dtype)
        L = np.zeros((LANES, S.shape[1]), S.dtype)
        lane = np.full(LANES, -1, np.int64)
        nxt = lo
        for j in range(LANES):
            nxt = _take(P, S, X, L, lane, j, nxt, hi, cfg, T)
        while True:
            busy = False
            for j in range(LANES):
                if lane[j] >= 0:
                    busy = True
                    start(eq.read_design(P, lane[j]), X, E, j, eq.read_state(L, j), cfg, T)
            if not busy:
                break
            stages(X, E, cfg, T)
            for j in range(LANES):
                d = lane[j]
                if d < 0:
                    continue
                state = eq.read_state(L, j)
                if X[_U(_FAR * LANES + j)] != T(0.0):
                    handoff[d] = 1
                else:
                    state = finish(eq.read_design(P, d), X, E, j, state, cfg, T)
                    if _running(state, cfg):
                        eq.write_state(L, j, state, T)
                        continue
                eq.write_state(S, d, state, T)
                nxt = _take(P, S, X, L, lane, j, nxt, hi, cfg, T)

    return jitable_variant(run_lanes, family)


run_liftoff_lanes = _lanes_loop(_start, _stages, _finish, "liftoff")
"""Lift-off: :func:`_lanes_loop` of :func:`_start`, :func:`_stages`, :func:`_finish`."""
run_free_lanes = _lanes_loop(_free_start, _free_stages, _free_finish, "free")
"""The free modes (lenient, strict): :func:`_lanes_loop` of their start, stages, finish."""


_OPTIONS = {"nogil": True, "cache": CACHE, "error_model": "numpy"}


@register_jitable
def _settings(settings, n_steps, mode, zoh):
    """The settings tuple ``cfg`` of :mod:`~strider_jax.engines.kernel.equations`."""
    return (settings[0], settings[1], settings[2], settings[3], settings[4], settings[5],
            settings[6], n_steps, mode, zoh)


@njit(**_OPTIONS)
def run_liftoff_lanes_rows(P, S, handoff, settings, n_steps, mode, zoh, lo, hi,  # noqa: ANN001, ANN201
                           T):  # noqa: ANN001
    """Lift-off designs ``lo..hi-1`` of ``P`` (B, N_PARAMS) from ``S`` (B, N_STATE), in
    place, in precision ``T`` (``numpy.float32`` or ``numpy.float64``, one compiled program
    each); ``handoff`` (B,) int8 marks the designs left to the scalar kernel."""
    run_liftoff_lanes(P, S, handoff, lo, hi, _settings(settings, n_steps, mode, zoh), T)


@njit(**_OPTIONS)
def run_free_lanes_rows(P, S, handoff, settings, n_steps, mode, zoh, lo, hi,  # noqa: ANN001, ANN201
                        T):  # noqa: ANN001
    """:func:`run_liftoff_lanes_rows` for the free modes (``mode`` lenient or strict)."""
    run_free_lanes(P, S, handoff, lo, hi, _settings(settings, n_steps, mode, zoh), T)
