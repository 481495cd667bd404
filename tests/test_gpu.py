"""The model on a CUDA GPU against the same designs on the CPU (skipped without a GPU).

fp64 on the GPU must give the CPU's failure codes and metrics to 1e-7 relative (the
same arithmetic, other fused kernels). fp32 on the GPU must give those of fp64 on the CPU
to 1e-3 of each metric's scale over the batch, plus 1e-5 for the fp32 floor of a metric
near zero (the lift-off mode's penetration: ~1e-6 m against ~1e-10 m in fp64). This is
checked on the designs that step in both with the stance hip well above the ground at
touchdown (``end_ratio < 10``: near a fall the ratio ``spacing / hip height`` and the cost
are ill-conditioned in fp32), in paper-compatible and lift-off contact.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from strider_jax import METRIC_NAMES, Config, design_from_columns, simulate

N = 64
BOX = {"l3": (0.5, 1.5), "l4": (1.2, 1.5), "c4": (0.05, 0.75), "k": (1.0, 10.0)}

pytestmark = pytest.mark.gpu


def _run(device: jax.Device, precision: str, contact: str) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(7)
    cols = {name: rng.uniform(lo, hi, N) for name, (lo, hi) in BOX.items()}
    config = Config(precision=precision, contact=contact)
    with jax.default_device(device):
        design = design_from_columns(cols, N, dtype=config.dtype)
        result = simulate(design, config).result
        assert {d.platform for d in result.failure.devices()} == {device.platform}
    return {k: np.array(v) for k, v in result.to_dict().items()}  # writable copies


@pytest.mark.parametrize("contact", ["lenient", "liftoff"])
def test_gpu_agrees_with_cpu(contact: str) -> None:
    cpu, gpu = jax.devices("cpu")[0], jax.devices("gpu")[0]
    ref = _run(cpu, "f64", contact)
    same = _run(gpu, "f64", contact)
    np.testing.assert_array_equal(same["failure"], ref["failure"])
    ok = ref["failure"] == 0
    assert ok.sum() >= N // 5
    for name in METRIC_NAMES:
        np.testing.assert_allclose(same[name][ok], ref[name][ok], rtol=1e-7, atol=1e-10,
                                   err_msg=name)
    single = _run(gpu, "f32", contact)
    # margin_floor = penetration_tol + lowest foot: compare the lowest foot (the precisions'
    # default tolerances differ, strider_jax.core.config.PENETRATION_TOL)
    single["margin_floor"] += (Config().resolved_penetration_tol
                               - Config(precision="f32").resolved_penetration_tol)
    both = ok & (single["failure"] == 0)
    assert both.sum() >= 0.9 * ok.sum()
    both &= np.abs(ref["end_ratio"]) < 10.0
    for name in METRIC_NAMES:
        scale = np.abs(ref[name][both]).max()
        np.testing.assert_allclose(single[name][both], ref[name][both], rtol=0.0,
                                   atol=1e-3 * scale + 1e-5, err_msg=name)
