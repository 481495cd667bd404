"""The fused lane-refill and kernel engines against the XLA engine (the reference of
agreement).

Both engines run the contact mode's own step function from the same release state and take
the metrics from the same ``step_result``; only the loop differs (one ``vmap``-ped loop
until the slowest design against lanes that stop and refill one by one). So on the
42-design agreement set (``tests/test_agreement.py``) in every contact mode they must give
the same failure codes and, in fp64, every metric to 1e-9 relative; quantities that are
zero up to rounding (a clearance of 1e-11 m when the foot never rose, a penetration of
1e-10 m) get an absolute floor of 1e-12 in their SI unit, since XLA may fuse the same
arithmetic differently in the two programs (in lenient mode the results are bitwise equal).
In fp32 the floor is 1e-5 of each metric's scale over the set plus 1e-6 absolute. The
results must not depend on the lane count (1, 7, B) and the sweep kernel must give what
:func:`simulate` gives.

The kernel engine (:mod:`strider_jax.engines.kernel`, a second implementation of the step
loop in numba) is held to the same fp64 bounds on the same set, sharing the XLA results
(more of its tests in ``tests/test_kernel.py``). In fp32 its arithmetic is not XLA's (libm
against XLA's own sin and cos), and fp32's own rounding error on this set reaches 1e-4 to
1e-1 of a metric's scale (a ratio over a hip height near zero; the time of a flat clearance
peak), so it is held to be as accurate as the XLA engine in fp32: identical codes and, on
the designs whose fp32 and fp64 codes agree, a distance from the fp64 result of at most
twice the XLA engine's own fp32 error plus 1e-5 of scale; for the foot-spacing ratios
``d / h`` (and the cost's ratio term) also what 1e-5 of the hip heights' scale in ``h``
makes of them, ``|d / h| eps_h / |h|``, which matters only where ``h`` is near zero (a
design that fell).
"""

from __future__ import annotations

import numpy as np
import pytest

from strider_jax import METRIC_NAMES, Config, Failure, design_from_columns, simulate
from strider_jax.engines.fused import simulate_fused
from strider_jax.engines.kernel import engine as kernel_engine
from strider_jax.sweep import evaluate
from test_agreement import _designs

RTOL, ATOL = 1e-9, 1e-12
F32_SCALE, F32_ATOL = 1e-5, 1e-6


def _run(contact: str, precision: str = "f64", engine: str = "xla",
         lanes: int | None = None) -> dict[str, np.ndarray]:
    cols = _designs()
    config = Config(contact=contact, precision=precision, engine=engine)
    design = design_from_columns(cols, len(cols["l3"]), dtype=config.dtype)
    if lanes is None:
        result = simulate(design, config).result
    else:
        result = simulate_fused(design, config, lanes=lanes)
    return {k: np.asarray(v) for k, v in result.to_dict().items()}


@pytest.fixture(scope="module")
def reference() -> dict[str, dict[str, np.ndarray]]:
    return {}


def _xla(reference: dict, contact: str, precision: str = "f64") -> dict[str, np.ndarray]:
    key = f"{contact}-{precision}"
    if key not in reference:
        reference[key] = _run(contact, precision, "xla")
    return reference[key]


def _assert_same(got: dict[str, np.ndarray], ref: dict[str, np.ndarray]) -> None:
    np.testing.assert_array_equal(got["failure"], ref["failure"])
    for name in METRIC_NAMES:
        np.testing.assert_allclose(got[name], ref[name], rtol=RTOL, atol=ATOL, err_msg=name)


@pytest.mark.parametrize("contact", ["lenient", "strict", "liftoff"])
def test_fused_agrees_with_xla_f64(reference, contact: str) -> None:
    ref = _xla(reference, contact)
    got = _run(contact, engine="fused")
    _assert_same(got, ref)
    # the set exercises the engine: designs that step, fail in flight and fail at release
    # (in strict mode every one of these designs dips below the ground before arming)
    codes = set(ref["failure"].tolist())
    assert (codes == {int(Failure.IMMEDIATE_CONTACT)} if contact == "strict"
            else 0 in codes and len(codes) >= 3), codes


@pytest.mark.slow
@pytest.mark.parametrize("contact", ["lenient", "liftoff"])
def test_fused_agrees_with_xla_f32(reference, contact: str) -> None:
    ref = _xla(reference, contact, "f32")
    got = _run(contact, "f32", "fused")
    np.testing.assert_array_equal(got["failure"], ref["failure"])
    for name in METRIC_NAMES:
        scale = np.abs(ref[name]).max()
        np.testing.assert_allclose(got[name], ref[name], rtol=0.0,
                                   atol=F32_SCALE * scale + F32_ATOL, err_msg=name)


@pytest.mark.parametrize("lanes", [1, 7])  # B = 42 lanes: the default, above
def test_lane_count_does_not_change_results(reference, lanes: int) -> None:
    _assert_same(_run("liftoff", lanes=lanes), _xla(reference, "liftoff"))


def test_sweep_kernel_uses_the_fused_engine(reference) -> None:
    cols = _designs()
    frame = evaluate(cols, {"engine": "fused", "contact": "lenient"}, chunk=16)
    ref = _xla(reference, "lenient")
    assert len(frame) == len(ref["failure"])
    labels = frame["failure"].astype(str).to_numpy()
    assert labels.tolist() == [Failure(int(f)).label for f in ref["failure"]]
    for name in METRIC_NAMES:
        np.testing.assert_allclose(frame[name].to_numpy(), ref[name], rtol=RTOL, atol=ATOL,
                                   err_msg=name)


def test_fused_engine_refuses_trajectories_and_gradients() -> None:
    design = design_from_columns({"l3": [0.5, 0.6]}, 2)
    for changes in ({"save_trajectory": True}, {"early_exit": False}):
        with pytest.raises(ValueError, match="engine = 'fused' is forward only"):
            simulate(design, Config(engine="fused", **changes))
    with pytest.raises(ValueError, match="engine = 'warp' is invalid; allowed: xla|fused|kernel"):
        Config(engine="warp")
    # auto: the kernel for a batch, xla for one design and wherever it must
    assert Config().resolved_engine("cpu", 2).value == "kernel"
    assert Config().resolved_engine("cpu", 1).value == "xla"
    assert Config().resolved_engine("gpu", 1000).value == "kernel"
    assert Config().resolved_engine("tpu", 1000).value == "xla"
    assert Config(save_trajectory=True).resolved_engine("cpu", 8).value == "xla"
    assert Config(early_exit=False).resolved_engine("cpu", 8).value == "xla"
    with pytest.raises(ValueError, match="engine = 'kernel' is forward only"):
        simulate(design, Config(engine="kernel", save_trajectory=True))


@pytest.mark.slow
def test_pallas_kernel_in_interpret_mode_agrees(reference) -> None:
    """The Pallas kernel (time loop inside, one program per block of designs) in
    interpret mode on 6 designs, blocks of 4 (one padded)."""
    from strider_jax.engines.pallas import simulate_pallas

    cols = {k: v[:6] for k, v in _designs().items()}
    config = Config(engine="xla", contact="lenient")
    result = simulate_pallas(design_from_columns(cols, 6), config, block=4, interpret=True)
    got = {k: np.asarray(v) for k, v in result.to_dict().items()}
    ref = {k: v[:6] for k, v in _xla(reference, "lenient").items()}
    _assert_same(got, ref)


@pytest.mark.parametrize("contact", ["lenient", "strict", "liftoff"])
def test_kernel_agrees_with_xla_f64(reference, contact: str) -> None:
    _assert_same(_run(contact, engine="kernel"), _xla(reference, contact))


def _f32_bounds(exact: dict, ref: dict, same: np.ndarray) -> dict[str, np.ndarray]:
    """Per metric: 1e-5 of its scale, twice the XLA engine's own fp32 error, 1e-6; and for
    the foot-spacing ratios ``d / h`` (and the cost's ratio term) what an error of 1e-5 of
    the hip heights' scale in ``h`` makes of them, ``|d / h| eps_h / |h|``: a design that
    fell ends with its hip near the ground, where the ratio is ill-conditioned (design 27
    of the set: ``h = -1.3e-4 m``, ``end_ratio = -2238``, which the fp32 XLA engine gets
    to 16.5)."""
    bounds = {}
    for name in METRIC_NAMES:
        scale = np.abs(ref[name][same]).max()
        own = np.abs(ref[name] - exact[name])[same].max()
        bounds[name] = np.full(len(same), F32_SCALE * scale + 2.0 * own + F32_ATOL)
    ratio_error = {}
    for when in ("start", "end"):
        ratio, spacing = exact[f"{when}_ratio"], exact[f"{when}_spacing"]
        hip = np.abs(spacing / np.where(ratio == 0, np.inf, ratio))
        eps_hip = F32_SCALE * np.nanmax(hip[same])
        ratio_error[when] = np.abs(ratio) * eps_hip / np.maximum(hip, 1e-30)
        bounds[f"{when}_ratio"] = bounds[f"{when}_ratio"] + ratio_error[when]
    # cost_ratio = w (end_ratio - start_ratio)^2: its error 2 |cost_ratio / difference| times
    # the difference's error
    difference = np.abs(exact["end_ratio"] - exact["start_ratio"])
    slope = 2.0 * np.abs(exact["cost_ratio"]) / np.maximum(difference, 1e-30)
    bounds["cost_ratio"] = bounds["cost_ratio"] + slope * (ratio_error["start"]
                                                           + ratio_error["end"])
    return bounds


def _within(got: dict, exact: dict, bounds: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Per metric and design: within ``bounds`` of the fp64 result."""
    return {name: np.abs(got[name] - exact[name]) <= bounds[name] for name in METRIC_NAMES}


def _agrees(got: dict, ref: dict, exact: dict, same: np.ndarray,
            bounds: dict[str, np.ndarray]) -> np.ndarray:
    """Per design: the fp32 XLA engine's failure code and, where the fp32 and fp64 codes
    agree (``same``), every metric :func:`_within` its bound of the fp64 result."""
    ok = got["failure"] == ref["failure"]
    for close in _within(got, exact, bounds).values():
        ok &= ~same | close
    return ok


def _disagreements(got: dict, ref: dict, exact: dict, same: np.ndarray,
                   bounds: dict[str, np.ndarray], apart: np.ndarray) -> dict[int, list[str]]:
    """For each design ``apart``: what disagrees, ``failure`` (the two codes) or
    ``metric: got, fp64, bound``."""
    close = _within(got, exact, bounds)
    return {int(i): ([f"failure {got['failure'][i]} against {ref['failure'][i]}"]
                     if got["failure"][i] != ref["failure"][i] else [])
            + [f"{name}: {got[name][i]:.7g}, {exact[name][i]:.7g}, {bounds[name][i]:.3g}"
               for name in METRIC_NAMES if same[i] and not close[name][i]]
            for i in np.flatnonzero(apart)}


@pytest.mark.parametrize("contact", ["lenient", "liftoff"])
def test_kernel_agrees_with_xla_f32(reference, contact: str) -> None:
    """fp32: every design agrees (:func:`_agrees`), at fp32's default ``penetration_tol``
    (1e-5 m, :data:`strider_jax.core.config.PENETRATION_TOL`).

    At fp64's 1e-6 m, design 4 of the set in lift-off grazes the back-contact threshold: the
    XLA engine (fp32 and fp64) and the fp64 kernel end it LANDED_BEHIND at 1.3881 s, the
    fp32 kernel IMMEDIATE_CONTACT at 1.1864 s. While the foot slides, fp32 holds its
    constraint to 1.5e-6 m (fp64: 1.5e-11 m); after lift-off (1.1862 s) the XLA engine's
    fp32 foot sinks to -7.6e-7 m, 2.4e-7 m above -1e-6 m, and the kernel's rounding (libm's
    sin and cos against XLA's) crosses it 0.2 ms after lift-off.
    """
    exact, ref = _xla(reference, contact), _xla(reference, contact, "f32")
    got = _run(contact, "f32", "kernel")
    same = ref["failure"] == exact["failure"]  # elsewhere fp32 flips the outcome itself
    assert same.sum() >= 0.8 * len(same)
    bounds = _f32_bounds(exact, ref, same)
    apart = ~_agrees(got, ref, exact, same, bounds)
    assert not apart.any(), _disagreements(got, ref, exact, same, bounds, apart)


def test_kernel_that_cannot_compile_falls_back_to_xla(reference, monkeypatch) -> None:
    """A kernel whose compile fails gives the XLA engine's results and one warning line."""
    def broken(target: str):
        raise RuntimeError("no numba here\nsecond line")

    kernel_engine._compiled.cache_clear()
    monkeypatch.setattr(kernel_engine, "_load", broken)
    try:
        with pytest.warns(RuntimeWarning) as record:
            got = _run("lenient", engine="kernel")
            _run("lenient", engine="kernel")  # the same failure warns once
    finally:
        kernel_engine._compiled.cache_clear()
    messages = [str(w.message) for w in record]
    assert len(messages) == 1 and "\n" not in messages[0], messages
    assert "falling back to engine = 'xla'" in messages[0] and "no numba here" in messages[0]
    _assert_same(got, _xla(reference, "lenient"))
