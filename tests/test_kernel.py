"""The kernel engine (:mod:`strider_jax.engines.kernel`) against the XLA engine.

The kernel is a second implementation of the step loop (numba, scalar code), so it is held
to the XLA engine on random designs beyond the 42-design agreement set of
``tests/test_fused.py`` and the 12 lift-off designs of ``tests/test_liftoff.py``: 1000
designs of the paper box with random friction, CG offset and start shank angle in each
contact mode, fp64, the same failure codes and every metric to 1e-9 relative (1e-12
absolute, as there). ``t_max = 1.2 s`` (the benchmarks' window) keeps the XLA runs short and
still ends most steps in a touchdown. Designs that :func:`strider_jax.physics.simulate` would refuse
(NaN, inf, out of range) ride in the same batches, run through the engines directly: they
get the XLA engine's failure codes and finite metrics. Also: the kernel's restated
constants, and (marked ``gpu``) the CUDA kernel against the CPU kernel.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

from strider_jax import METRIC_NAMES, Config, Failure, design_from_columns
from strider_jax.core.types import RUNNING
from strider_jax.engines.kernel import equations
from strider_jax.engines.kernel.engine import simulate_kernel
from strider_jax.physics.contact import JAM_FRACTION, Phase
from strider_jax.physics.modes.liftoff import MIN_STEP_FRACTION, REFINE_MARGIN
from strider_jax.physics.simulate import _simulate_jit

RTOL, ATOL = 1e-9, 1e-12
N_RANDOM = 1000
T_MAX = 1.2
# designs simulate() refuses: NaN and inf inputs, a gain far out of range (diverges), a
# shank too short to reach the ground (no release pose), a negative friction coefficient
BAD = [{"k": np.nan}, {"l3": np.inf}, {"k": 1e9}, {"l4": 0.05}, {"mu": -1.0},
       {"cg_offset": np.nan}, {"kp": np.nan}, {"tau_max_rotator": np.nan}]


def _columns() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(27)
    n = N_RANDOM
    cols = {"l3": rng.uniform(0.5, 1.5, n), "l4": rng.uniform(0.5, 1.5, n),
            "k": rng.uniform(1.0, 10.0, n), "mu": rng.uniform(0.0, 1.0, n),
            "cg_offset": rng.uniform(-0.02, 0.05, n),
            "shank_angle0_deg": rng.uniform(-5.0, 5.0, n),
            "kp": np.full(n, 40.0), "tau_max_rotator": np.full(n, np.inf)}
    cols["c4"] = rng.uniform(0.0, 1.0, n) * np.minimum(0.75, cols["l4"])
    defaults = {name: float(np.median(v)) for name, v in cols.items()}
    defaults.update(kp=40.0, tau_max_rotator=np.inf)
    for bad in BAD:
        for name in cols:
            cols[name] = np.append(cols[name], bad.get(name, defaults[name]))
    return cols


@pytest.fixture(scope="module")
def designs():
    cols = _columns()
    return design_from_columns(cols, len(cols["l3"]))


def _as_numpy(result) -> dict[str, np.ndarray]:
    return {k: np.asarray(v) for k, v in result.to_dict().items()}


@pytest.mark.parametrize("contact", ["lenient", "strict", "liftoff"])
def test_kernel_agrees_with_xla_on_random_designs(designs, contact: str) -> None:
    config = Config(contact=contact, t_max=T_MAX, engine="xla")
    ref = _as_numpy(_simulate_jit(designs, config).result)
    got = _as_numpy(simulate_kernel(designs, config))
    np.testing.assert_array_equal(got["failure"], ref["failure"])
    for name in METRIC_NAMES:
        np.testing.assert_allclose(got[name], ref[name], rtol=RTOL, atol=ATOL, err_msg=name)
        assert np.all(np.isfinite(got[name])), name
    np.testing.assert_array_equal(got["valid"], ref["valid"])
    codes = np.bincount(ref["failure"][:N_RANDOM], minlength=len(Failure))
    # the set covers touchdown (in strict mode every design dips before arming)
    assert codes[Failure.OK] >= 100 or (contact == "strict" and codes[2] >= 100), codes
    bad = np.delete(ref["failure"][N_RANDOM:], 4)  # mu < 0 is harmless off liftoff
    assert np.all(bad != int(Failure.OK)), bad  # every other refused design fails


@pytest.mark.parametrize("contact", ["lenient", "liftoff"])
def test_no_peak_after_the_step_ends(designs, contact: str) -> None:
    """The foot's clearance peak lies within the step, also for a design that diverges:
    ``max_speed`` 5 rad/s stops many mid-step (a step not taken keeps the state's foot;
    recomputing it from ``y0`` could lift it by an ulp and date the peak ``dt`` late)."""
    got = _as_numpy(simulate_kernel(designs, Config(contact=contact, t_max=T_MAX,
                                                    max_speed=5.0)))
    assert np.sum(got["failure"] == int(Failure.DIVERGED)) >= 50
    late = got["clearance_peak_time"] > got["step_time"] + 1e-12
    assert not late.any(), np.flatnonzero(late)


def test_restated_constants_match() -> None:
    """The kernel restates the outcome codes, phases and step-control constants."""
    assert equations.RUNNING == RUNNING
    for failure in Failure:
        assert getattr(equations, failure.name) == int(failure)
    for phase in Phase:
        assert getattr(equations, phase.name) == int(phase)
    assert equations.REFINE_MARGIN == REFINE_MARGIN
    assert equations.MIN_STEP_FRACTION == MIN_STEP_FRACTION
    assert equations.JAM_FRACTION == JAM_FRACTION


def _kernel_rows(designs, config: Config) -> tuple[np.ndarray, np.ndarray, tuple]:
    """The kernel's inputs for ``designs`` under ``config``: the design rows ``P`` and the
    release-state rows ``S`` (host arrays, one row a design) and the rest of a runner's
    arguments (settings row, ``n_steps``, mode, ``zoh = 0``)."""
    from strider_jax.engines.kernel import engine
    from strider_jax.physics import modes

    _, params, states = engine._prepare(designs.astype(config.dtype), config)
    dtype = np.dtype(config.dtype)
    n = designs.batch_shape[0]
    tail = (engine.settings_row(config), np.int64(modes.n_steps(config)),
            np.int64(engine._MODES[config.contact]), np.int64(0))
    return np.array(params, dtype)[:n], np.array(states, dtype)[:n], tail


@pytest.mark.parametrize("precision", ["f64", "f32"])
@pytest.mark.parametrize("contact", ["lenient", "strict", "liftoff"])
def test_simd_lanes_equal_the_scalar_kernel(designs, contact: str, precision: str) -> None:
    """The CPU's SIMD lanes (:mod:`strider_jax.engines.kernel.lanes`) give the scalar
    kernel's final states bit for bit on the random set (the same operations, vectorised),
    with the designs they hand off (an angle beyond ``NEAR_ANGLE`` in a step) finished by
    the scalar kernel; at least one design here is handed off."""
    from strider_jax.engines.kernel import cpu

    config = Config(contact=contact, t_max=T_MAX, precision=precision)
    P, S, tail = _kernel_rows(designs, config)
    dtype, n = np.dtype(config.dtype), len(P)
    f32, liftoff = precision == "f32", contact == "liftoff"
    scalar = S.copy()
    run_scalar = {(True, True): cpu._liftoff_f32, (False, True): cpu._liftoff_f64,
                  (True, False): cpu._free_f32, (False, False): cpu._free_f64}[f32, liftoff]
    run_scalar(P, scalar, *tail, np.int64(0), np.int64(n))
    np.testing.assert_array_equal(cpu.run_cpu(P, S.copy(), *tail), scalar)
    run_lanes = cpu.run_liftoff_lanes_rows if liftoff else cpu.run_free_lanes_rows
    handoff, alone = np.zeros(n, np.int8), S.copy()
    run_lanes(P, alone, handoff, *tail, np.int64(0), np.int64(n), dtype.type)
    assert 1 <= handoff.sum() < n // 10, handoff.sum()
    running = alone[:, 25] == RUNNING
    assert np.all(running[handoff == 1]) and not np.any(running[handoff == 0])


@pytest.mark.gpu
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_cuda_kernel_agrees_with_cpu_kernel(designs, precision: str) -> None:
    """One thread per design on the GPU against the CPU kernel, liftoff: the same codes,
    fp64 to 1e-9 relative (the same source; the libm differs), fp32 to 1e-4 of scale for
    99 % of the designs and to 1e-2 for all. In fp32 the libms' rounding moves an event
    near a graze by a step or so (the H200, 2026-12-24: 2 of 1000 designs' ``step_time``
    by 0.2 and 0.4 ms), the same budget as for the failure codes."""
    config = Config(contact="liftoff", t_max=T_MAX, precision=precision)
    d = designs.astype(config.dtype)
    cpu = _as_numpy(simulate_kernel(d, config, target="cpu"))
    gpu = _as_numpy(simulate_kernel(d, config, target="cuda"))
    same = cpu["failure"] == gpu["failure"]
    assert same.mean() >= (1.0 if precision == "f64" else 0.99)
    for name in METRIC_NAMES:
        if precision == "f64":
            np.testing.assert_allclose(gpu[name][same], cpu[name][same], rtol=RTOL,
                                       atol=ATOL, err_msg=name)
        else:
            scale = np.abs(cpu[name][same]).max()
            error = np.abs(gpu[name][same] - cpu[name][same])
            close = error <= 1e-4 * scale + 1e-6
            assert close.mean() >= 0.99, (name, np.flatnonzero(~close)[:10])
            np.testing.assert_allclose(gpu[name][same], cpu[name][same], rtol=0.0,
                                       atol=1e-2 * scale + 1e-6, err_msg=name)


@pytest.mark.gpu
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_cuda_results_do_not_depend_on_the_batch(designs, precision: str) -> None:
    """On the GPU too a design's result is the one it gets in another batch, bit for bit:
    5 designs (padded to one block of ``ROW_BLOCK["cuda"]`` rows) against the same 5 in
    the batch of all 1008 and, past one block, of 1008 repeated 17 times."""
    config = Config(contact="liftoff", t_max=T_MAX, precision=precision)
    d = designs.astype(config.dtype)
    few = _as_numpy(simulate_kernel(jax.tree.map(lambda x: x[:5], d), config, target="cuda"))
    every = _as_numpy(simulate_kernel(d, config, target="cuda"))
    many = _as_numpy(simulate_kernel(jax.tree.map(lambda x: np.concatenate([x] * 17), d),
                                     config, target="cuda"))
    for name, value in few.items():
        np.testing.assert_array_equal(value, every[name][:5], err_msg=name)
        np.testing.assert_array_equal(every[name], many[name][-1008:], err_msg=name)


@pytest.mark.gpu
@pytest.mark.parametrize("contact", ["liftoff", "lenient"])
def test_cuda_schedules_and_out_of_line_callees_agree(designs, monkeypatch,
                                                      contact: str) -> None:
    """The queue schedule (threads taking designs from an atomic counter, in fewer blocks
    than designs) and callees kept out of line run the same operations a design compiled
    into another kernel, where NVVM may fuse another multiply and add: against the grid
    schedule at most 0.5 % of the failure codes differ (H100, 2026-12-25: 42 of 1e6
    paper-box designs, all at a graze; none of these 1000) and elsewhere the joint angles
    and rates agree as the CUDA and CPU kernels' metrics must in fp32: to 1e-4 of each
    column's scale for 99 % of the designs and to 1e-2 for all (an event near a graze may
    move by a step). A bound of 1e-3 for all failed on its first GPU run (H200,
    2026-12-25)."""
    from strider_jax.engines.kernel import gpu

    config = Config(contact=contact, t_max=T_MAX, precision="f32")
    P, S, tail = _kernel_rows(designs, config)
    settings, n_steps, mode, zoh = tail
    monkeypatch.setattr(gpu, "SCHEDULE", "grid")
    grid = gpu.run_cuda(P, S, *tail)
    monkeypatch.setattr(gpu, "SCHEDULE", "queue")
    queued = gpu.run_cuda(P, S, *tail)
    assert gpu._launch(np.dtype(np.float32), mode, 10**7, "queue")[1] < 10**7 // 128
    names = ("trig", "trig_near", "liftoff_dynamics_cs", "free_dynamics_cs")
    kernel, blocks, extra = gpu._launch(np.dtype(np.float32), mode, len(P), "queue")
    fresh = gpu.cuda.jit(kernel.py_func)  # compiled anew, its callees out of line
    d_states = gpu.cuda.to_device(S)
    with gpu.out_of_line(names) as marked:
        fresh[blocks, gpu.THREADS_PER_BLOCK](gpu.cuda.to_device(P), d_states,
                                             gpu.cuda.to_device(settings), n_steps, mode,
                                             zoh, *extra)
    assert sum(marked) >= 1
    for final in (queued, d_states.copy_to_host()):
        same = final[:, 25] == grid[:, 25]  # the failure codes
        assert same.mean() >= 0.995
        y, ref = final[same, :10], grid[same, :10]  # angles and rates
        scale = np.max(np.where(np.isfinite(ref), np.abs(ref), 0.0), axis=0)
        agree = (y == ref) | (np.isnan(y) & np.isnan(ref))  # an inf only against itself
        error = np.where(agree, 0.0, np.abs(y - ref))
        worst = np.nan_to_num(error / (scale + 1e-6), nan=np.inf).max(axis=1)
        assert np.mean(worst <= 1e-4) >= 0.99, (np.sort(worst)[-10:], len(worst))
        assert worst.max() <= 1e-2, (np.flatnonzero(worst > 1e-2)[:10], np.sort(worst)[-10:])


def test_numpy_row_stack_shim(monkeypatch) -> None:
    """numba-cuda looks up ``numpy.row_stack`` (gone in numpy 2.5): the shim sets it to
    ``numpy.vstack`` only where it is missing."""
    from strider_jax.engines.kernel.gpu import numpy_row_stack_shim

    monkeypatch.delattr(np, "row_stack", raising=False)
    assert numpy_row_stack_shim() and getattr(np, "row_stack") is np.vstack  # noqa: B009
    sentinel = object()
    monkeypatch.setattr(np, "row_stack", sentinel)
    assert not numpy_row_stack_shim() and getattr(np, "row_stack") is sentinel  # noqa: B009


def test_mark_noinline_marks_only_the_named_definitions() -> None:
    """The CUDA kernels' out-of-line callees: ``noinline`` goes on the definitions of the
    named numba functions only (by their mangled ``<len><name>B``, so ``trig`` does not
    match ``trig_near``), at the end of the definition's line (llvmlite opens the body on
    the next), once."""
    from strider_jax.engines.kernel.gpu import mark_noinline

    ir = "\n".join([
        'define linkonce_odr i32 @"_ZN3pkg9equations4trigB3v10E5Tuple"(float* %"r", '
        'float %"y.0")', "{",
        "  ret i32 0", "}",
        'define linkonce_odr i32 @"_ZN3pkg9equations9trig_nearB3v16E"(float %"a") #0 {',
        'declare i32 @"_ZN3pkg9equations4trigB3v10E"(float %"y.0")',
        'call i32 @"_ZN3pkg9equations4trigB3v10E5Tuple"(float* %"r", float %"y.0")'])
    out, marked = mark_noinline(ir, ("trig",))
    lines = out.split("\n")
    assert marked == 1 and lines[0].endswith('float %"y.0") noinline')
    assert lines[1:] == ir.split("\n")[1:]
    again, marked_again = mark_noinline(out, ("trig",))
    assert (again, marked_again) == (out, 0)
    both, n_both = mark_noinline(ir, ("trig", "trig_near"))
    assert n_both == 2 and both.split("\n")[4].endswith(") #0 noinline {")


def test_batch_sizes_share_compiled_programs(designs) -> None:
    """Batches of 5 and 9 designs pad to 16 rows for the engine's JAX programs: the second
    size compiles nothing (no XLA compile at all, counted by ``jax.monitoring``), and each
    design's result is the one it gets in a bigger batch, bit for bit, also in the batch of
    all 1008 (padded to 1024: its release states and metrics came from other XLA code,
    which rounded some rows differently, before the programs ran in 16-row blocks)."""
    from strider_jax.core.batching import padded_size

    assert [padded_size(n) for n in (0, 1, 16, 17, 65536, 65537)] == [
        16, 16, 16, 32, 65536, 2 * 65536]
    config = Config(contact="liftoff", t_max=0.3)
    d = designs.astype(config.dtype)
    first, second = (jax.tree.map(np.asarray, jax.tree.map(lambda x, k=k: x[:k], d))
                     for k in (5, 9))
    few = _as_numpy(simulate_kernel(first, config))
    compiles = []

    def count(event: str, duration: float, **kwargs) -> None:  # noqa: ANN003
        if event == "/jax/core/compile/backend_compile_duration":
            compiles.append(duration)

    jax.monitoring.register_event_duration_secs_listener(count)
    try:
        more = _as_numpy(simulate_kernel(second, config))
    finally:
        jax.monitoring.unregister_event_duration_listener(count)
    assert not compiles
    every = _as_numpy(simulate_kernel(d, config))
    for name, value in few.items():
        np.testing.assert_array_equal(value, more[name][:5], err_msg=name)
        np.testing.assert_array_equal(more[name], every[name][:9], err_msg=name)
        assert value.shape == (5,), name


def test_a_failing_run_falls_back_and_bad_threads_are_refused(designs, monkeypatch) -> None:
    """A kernel that compiles but fails on a batch (a scalar hand-off loop that cannot
    compile, say) gives the XLA engine's results and one warning; a bad
    ``STRIDER_KERNEL_THREADS`` is the user's error, named, not a fallback."""
    from strider_jax import simulate
    from strider_jax.engines.kernel import engine

    def runner(P, S, *args):  # noqa: ANN001, ANN202
        if len(P):
            raise RuntimeError("lowering failed\nsecond line")
        return S

    few = jax.tree.map(lambda x: x[:4], designs)
    config = Config(contact="lenient", t_max=0.3)
    engine._compiled.cache_clear()
    monkeypatch.setattr(engine, "_load", lambda target: runner)
    try:
        with pytest.warns(RuntimeWarning, match=rf"the {engine.kernel_target()} kernel failed "
                                                r"\(RuntimeError: lowering failed\); "
                                                r"falling back"):
            got = _as_numpy(simulate(few, config.replace(engine="kernel")).result)
    finally:
        engine._compiled.cache_clear()
    ref = _as_numpy(simulate(few, config.replace(engine="xla")).result)
    for name, value in ref.items():
        np.testing.assert_array_equal(got[name], value, err_msg=name)
    monkeypatch.undo()
    monkeypatch.setenv("STRIDER_KERNEL_THREADS", "two")
    with pytest.raises(ValueError, match="STRIDER_KERNEL_THREADS = 'two' is invalid"):
        simulate_kernel(few, config, target="cpu")  # the CPU's threads (a GPU has none)


_LANES_SCRIPT = """
import sys
import numpy as np
from strider_jax.engines.kernel import lanes

rows = np.load(sys.argv[1])
for family in sys.argv[2].split(","):
    run = lanes.run_free_lanes_rows if family == "free" else lanes.run_liftoff_lanes_rows
    P, S, settings = rows[f"{family}_P"], rows[f"{family}_S"].copy(), rows[f"{family}_set"]
    n_steps, mode = (int(v) for v in rows[f"{family}_int"])
    run(P, S, np.zeros(len(P), np.int8), settings, n_steps, mode, 0, 0, len(P), np.float32)
    np.save(f"{sys.argv[3]}-{family}.npy", S)
    stats = run.stats  # numba's disk cache: loaded (hits) or compiled (misses)
    np.save(f"{sys.argv[3]}-{family}-cache.npy",
            [sum(stats.cache_hits.values()), sum(stats.cache_misses.values())])
"""


def test_cached_programs_of_two_mode_families_stay_apart(designs, tmp_path) -> None:
    """Two processes compile the lanes' loops of the free modes and of lift-off into one
    empty numba cache; a third loads both and runs them: each gives what its own compile
    gave, bit for bit. (The factory-made loops once shared numba's symbol name across
    processes, and the third process ran the free body for lift-off designs:
    ``_cache.jitable_variant``.)"""
    import os
    import subprocess
    import sys

    rows, few = {}, jax.tree.map(lambda x: x[:32], designs)
    for family, contact in (("free", "lenient"), ("liftoff", "liftoff")):
        P, S, (settings, n_steps, mode, _) = _kernel_rows(
            few, Config(contact=contact, t_max=T_MAX, precision="f32"))
        rows.update({f"{family}_P": P, f"{family}_S": S, f"{family}_set": settings,
                     f"{family}_int": np.array([n_steps, mode])})
    np.savez(tmp_path / "rows.npz", **rows)
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}

    def run(families: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-c", _LANES_SCRIPT, str(tmp_path / "rows.npz"),
                                 families, str(tmp_path / families.replace(",", "+"))],
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                text=True)

    def finish(job: subprocess.Popen) -> None:
        try:
            _, err = job.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            job.kill()
            _, err = job.communicate()
        assert job.returncode == 0, err

    for job in [run("free"), run("liftoff")]:  # one compile each, side by side
        finish(job)
    finish(run("free,liftoff"))
    for family in ("free", "liftoff"):
        hits, misses = np.load(tmp_path / f"free+liftoff-{family}-cache.npy")
        assert hits >= 1 and misses == 0, (family, hits, misses)  # loaded, not compiled
        assert np.load(tmp_path / f"{family}-{family}-cache.npy")[1] >= 1  # compiled there
        np.testing.assert_array_equal(np.load(tmp_path / f"free+liftoff-{family}.npy"),
                                      np.load(tmp_path / f"{family}-{family}.npy"),
                                      err_msg=family)
    free, liftoff = (np.load(tmp_path / f"{f}-{f}.npy") for f in ("free", "liftoff"))
    assert not np.array_equal(free[:, 25], liftoff[:, 25])  # the families differ here


def test_no_writable_cache_directory_compiles_without_a_disk_cache() -> None:
    """Where no numba cache locator finds a writable directory, the kernels are defined
    without ``cache=True`` (which would raise "no locator available")."""
    from strider_jax.engines.kernel import _cache

    class Nowhere:
        @classmethod
        def from_function(cls, py_func, py_file):  # noqa: ANN001, ANN206
            return None

    class Here(Nowhere):
        @classmethod
        def from_function(cls, py_func, py_file):  # noqa: ANN001, ANN206
            return cls()

    assert not _cache.writable([Nowhere, Nowhere])
    assert _cache.writable([Nowhere, Here])
