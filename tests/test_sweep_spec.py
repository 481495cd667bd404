"""Sweep specs, axes, samplers and the results directory, without compiling the kernel."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from strider_jax import METRIC_NAMES, PARAM_NAMES, make_design
from strider_jax.sweep import (
    SpecError,
    invalid_mask,
    load,
    load_manifest,
    parse_spec,
    results,
    store,
    top_designs,
)
from strider_jax.sweep.distributed import ProcessInfo, share
from strider_jax.tables.frames import FAILURE_DTYPE

SWEEPS = Path(__file__).resolve().parents[1] / "sweeps"


def spec_text(**tables: str) -> str:
    base = {"settings": "t_max = 0.8", "axes": "k = { values = [1.0, 5.0] }"}
    base.update(tables)
    return "\n".join(f"[{name}]\n{body}" for name, body in base.items() if body is not None)


# ---------------------------------------------------------------- spec parsing


def test_grid_ids_and_order() -> None:
    spec = parse_spec(spec_text(axes="l3 = { start = 0.5, stop = 1.5, num = 3 }\n"
                                     "k = [1.0, 2.0]"))
    assert spec.n_designs == 6
    assert spec.axis_names == ("l3", "k")
    cols = spec.space.columns(0, 6)
    np.testing.assert_array_equal(cols["l3"], [0.5, 0.5, 1.0, 1.0, 1.5, 1.5])
    np.testing.assert_array_equal(cols["k"], [1.0, 2.0] * 3)


def test_sample_crossed_with_axes_slowest() -> None:
    spec = parse_spec(spec_text(axes="k = [1.0, 2.0, 3.0]",
                                sample='method = "sobol"\nn = 8\nseed = 3\n'
                                       "[sample.params]\nl3 = [0.5, 1.5]"))
    assert spec.n_designs == 24 and spec.axis_names == ("l3", "k")
    cols = spec.space.columns(0, 24)
    np.testing.assert_array_equal(cols["k"], np.tile([1.0, 2.0, 3.0], 8))
    l3 = cols["l3"].reshape(8, 3)
    assert np.all(l3 == l3[:, :1]) and len(np.unique(l3[:, 0])) == 8
    assert np.all((l3 >= 0.5) & (l3 <= 1.5))


@pytest.mark.parametrize("method", ["random", "sobol", "lhs"])
def test_samples_do_not_depend_on_chunking(method: str) -> None:
    text = spec_text(axes=None, sample=f'method = "{method}"\nn = 70000\nseed = 7\n'
                     "[sample.params]\nl3 = [0.5, 1.5]\n"
                     'k = { low = 1.0, high = 10.0, scale = "log" }')
    spec = parse_spec(text)
    whole = spec.space.columns(0, spec.n_designs)
    fresh = parse_spec(text)
    edges = [0, 13, 4096, 65535, 65537, 70000]
    parts = [fresh.space.columns(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]
    for name in ("l3", "k"):
        np.testing.assert_array_equal(np.concatenate([p[name] for p in parts]), whole[name])
    assert whole["k"].min() >= 1.0 and whole["k"].max() <= 10.0
    # log-uniform: log k is spread evenly
    assert abs(np.median(np.log10(whole["k"])) - 0.5) < 0.02
    # resumed out of order still gives the same points (Sobol' re-seeks)
    back = spec.space.columns(100, 200)
    np.testing.assert_array_equal(back["l3"], whole["l3"][100:200])


def test_lhs_strata() -> None:
    spec = parse_spec(spec_text(axes=None, sample='method = "lhs"\nn = 50\nseed = 1\n'
                                "[sample.params]\nphi0 = [0.0, 1.0]\nl4 = [0.5, 1.5]"))
    u = spec.space.columns(0, 50)["phi0"]
    np.testing.assert_array_equal(np.sort(np.floor(u * 50)), np.arange(50))


def test_random_axis_is_a_crossed_factor() -> None:
    spec = parse_spec(spec_text(axes='l3 = { random = "uniform", low = 0.5, high = 1.5, '
                                     'n = 4, seed = 2 }\nk = [1.0, 2.0]'))
    cols = spec.space.columns(0, 8)
    assert spec.n_designs == 8 and len(np.unique(cols["l3"])) == 4
    again = parse_spec(spec_text(axes='l3 = { random = "uniform", low = 0.5, high = 1.5, '
                                      'n = 4, seed = 2 }\nk = [1.0, 2.0]'))
    np.testing.assert_array_equal(again.space.columns(0, 8)["l3"], cols["l3"])


def test_spec_hash_ignores_chunk_and_names_but_not_values() -> None:
    a = parse_spec('name = "a"\n' + spec_text(run="chunk = 8"))
    b = parse_spec('name = "b"\n' + spec_text(run="chunk = 64"))
    c = parse_spec(spec_text(axes="k = [1.0, 6.0]"))
    assert a.hash() == b.hash() != c.hash()
    assert a.hash("f32") != a.hash("f64")


@pytest.mark.parametrize(("tables", "message"), [
    ({"output": "trajectory = true"}, "output: unknown key 'trajectory'"),
    ({"run": "chunks = 8"}, "run: unknown key 'chunks'"),
    ({"axes": "l9 = [1.0]"}, "unknown design parameter 'l9'"),
    ({"settings": "l9 = 1.0"}, "unknown setting 'l9'"),
    ({"axes": "l3 = { start = 1.5, stop = 0.5, num = 3 }"}, "inverted range"),
    ({"axes": "l3 = { start = 0.5, stop = 0.5, num = 3 }"}, "empty range"),
    ({"axes": "l3 = { start = 0.5, stop = 1.5, num = 0 }"}, "axes.l3.num = 0 is invalid"),
    ({"axes": "l3 = { start = 0.5, stop = 1.5, num = 2.5 }"}, "expected an integer"),
    ({"axes": "l3 = []"}, "axes.l3.values must be a non-empty list"),
    ({"axes": "l3 = { start = 0.5, stop = 1.5, n = 4 }"},
     "unknown key 'n'; allowed keys: start, stop, num, scale (an axis is one of "
     "{values = [...]}, {start, stop, num[, scale]} or {random, low, high, n"),
    ({"axes": "l3 = { low = 0.5, high = 1.5, num = 4 }"},
     "unknown key 'low'; allowed keys: start, stop, num, scale (an axis is one of {values"),
    ({"axes": "l3 = { start = 0.5, stop = 1.5, num = 1 }"}, "num = 1 gives start = 0.5 only"),
    ({"axes": "l3 = [0.6, 0.7, 0.6]"}, "axes.l3.values[2] = 0.6 repeats axes.l3.values[0]"),
    ({"axes": 'l3 = { random = "uniform", low = 0.5, high = 1.5, n = 4, seed = 1.5 }'},
     "axes.l3.seed = 1.5 is invalid; expected an integer"),
    ({"axes": 'l3 = { random = "uniform", low = 0.5, high = 1.5, n = 4, seed = "x" }'},
     "seed = 'x' is invalid"),
    ({"axes": None, "sample": 'method = "sobol"\nn = 8\nseed = 0.5\n[sample.params]\n'
                              "l3 = [0.5, 1.5]"}, "sample.seed = 0.5 is invalid"),
    ({"axes": None, "sample": 'method = "halton"\nn = 8\n[sample.params]\nl3 = [0.5, 1.5]'},
     "sample.method = 'halton' is invalid"),
    ({"axes": None, "sample": 'method = "sobol"\nn = 0\n[sample.params]\nl3 = [0.5, 1.5]'},
     "sample.n = 0 is invalid"),
    ({"axes": None, "sample": 'method = "sobol"\nn = 8\n[sample.params]\nl3 = [1.5, 0.5]'},
     "sample.params.l3: inverted range"),
    ({"axes": None, "sample": 'method = "sobol"\nn = 8\n[sample.params]\n'
                              'k = { low = 0.0, high = 5.0, scale = "log" }'}, "needs low > 0"),
    ({"axes": "l3 = { start = -0.5, stop = 1.5, num = 3 }"}, "outside the allowed range of l3"),
    ({"axes": "c4 = [1.4, 1.5]\nl4 = [0.5, 1.3]"}, "every design is invalid: c4 >= 1.4"),
    ({"axes": "c4 = [1.4, 1.5]"}, "every design is invalid"),
    ({"axes": "c4 = [0.0, 0.75]\nl4 = [0.5, 1.5]"}, 'invalid = "skip"'),
    ({"axes": "dt = [0.001, 0.002]"}, "static setting and cannot be swept"),
    ({"settings": "k = 2.0"}, "both swept and fixed"),
    ({"axes": "k = [1.0]", "sample": 'method = "random"\nn = 4\n[sample.params]\nk = [1, 2]'},
     "swept twice"),
    ({"axes": None}, "nothing is swept"),
    ({"settings": "t_max = -1.0"}, "t_max = -1.0 is invalid"),
    ({"settings": 'contact = "sticky"'}, "contact = 'sticky' is invalid"),
    ({"settings": "m4 = -1.0"}, "m4 = -1.0 is invalid"),
    ({"output": "trajectories = 1"}, "output.trajectories = 1 is invalid"),
])
def test_spec_errors_name_the_key(tables: dict[str, str], message: str) -> None:
    with pytest.raises(SpecError, match=message.replace("(", r"\(").replace("[", r"\[")):
        parse_spec(spec_text(**tables), source="bad.toml")


def test_unknown_top_level_key_and_bad_toml() -> None:
    with pytest.raises(SpecError, match="spec: unknown key 'axis'"):
        parse_spec('[axis]\nk = [1.0]')
    with pytest.raises(SpecError, match="not valid TOML"):
        parse_spec("[axes\nk = 1")


def test_trajectories_limited_to_small_sweeps() -> None:
    with pytest.raises(SpecError, match="use output.best"):
        parse_spec(spec_text(axes="k = { start = 1.0, stop = 9.0, num = 20000 }",
                             output="trajectories = true"))


def test_skip_counts_invalid_designs() -> None:
    spec = parse_spec(spec_text(axes="l4 = [0.5, 1.0, 1.5]\nc4 = [0.25, 0.75]",
                                run='invalid = "skip"'))
    cols = spec.space.columns(0, spec.n_designs)
    bad, reasons = invalid_mask(cols, make_design())
    np.testing.assert_array_equal(bad, [False, True, False, False, False, False])
    assert reasons == {"c4 > l4": 1}


def test_invalid_mask_ranges() -> None:
    bad, reasons = invalid_mask({"l3": np.array([0.5, -1.0, np.nan, 0.05])}, make_design())
    np.testing.assert_array_equal(bad, [False, True, True, True])
    assert reasons == {"l3 range": 2, "c3 > l3": 1}


def test_shipped_specs_are_valid() -> None:
    files = sorted(SWEEPS.glob("*.toml"))
    names = {f.stem for f in files}
    assert {"paper_grid_lenient", "oat_l3", "oat_l4", "oat_c4", "k_map", "gpu_1m",
            "gpu_100m", "paper_grid_liftoff", "valid_steps"} <= names
    from strider_jax.sweep import load_spec

    specs = {f.stem: load_spec(f) for f in files}
    assert set(specs["paper_grid_lenient"].axis_names) == {"l3", "l4", "c4", "k"}
    assert specs["gpu_1m"].n_designs == 10**6
    assert specs["gpu_100m"].n_designs == 10**8
    for stem in ("oat_l3", "oat_l4", "oat_c4"):
        assert specs[stem].trajectories and specs[stem].axis_names == (stem[4:],)
    assert set(specs["k_map"].axis_names) == {"k", "c4"}
    lift, paper = specs["paper_grid_liftoff"], specs["paper_grid_lenient"]
    assert lift.config().contact.value == "liftoff" and paper.config().contact.value == "lenient"
    assert lift.n_designs == paper.n_designs and lift.axis_names == paper.axis_names
    # the main job: the release pose is part of the design, in the physical (default) model
    main = specs["valid_steps"]
    assert set(main.axis_names) == {"l3", "l4", "c4", "k", "shank_angle0_deg", "cg_offset"}
    assert main.config().contact.value == "liftoff" and main.n_designs == 1024


# ---------------------------------------------------------------- results files


def _fake_chunk(out: Path, index: int, ids: np.ndarray, cost: np.ndarray,
                failure: np.ndarray) -> None:
    n = len(ids)
    params = {name: np.full(n, 0.5) for name in PARAM_NAMES}
    metrics = {name: np.zeros(n) for name in METRIC_NAMES}
    metrics["cost"] = cost
    meta = {"chunk": index, "rows": n, "invalid": 1, "invalid_by": {"c4 > l4": 1},
            "failures": {"ok": int((failure == 0).sum()), "fell": int((failure == 4).sum())}}
    table = store.chunk_table(ids, params, metrics, failure, meta, np.float64)
    store.write_table(table, store.chunk_path(out, index))


@pytest.fixture()
def fake_dir(tmp_path: Path) -> Path:
    out = tmp_path / "fake"
    out.mkdir()
    store.write_json({"name": "fake", "axes": ["l3"], "n_chunks": 3, "chunk": 4},
                       out / store.MANIFEST)
    _fake_chunk(out, 1, np.array([4, 5, 7]), np.array([3.0, 1.0, np.nan]), np.array([0, 0, 0]))
    _fake_chunk(out, 0, np.array([0, 1, 2, 3]), np.array([2.0, 0.5, 9.0, 100.0]),
                np.array([0, 0, 0, 4]))
    return out


def test_load_round_trip(fake_dir: Path) -> None:
    df = load(fake_dir)
    assert df["design_id"].tolist() == [0, 1, 2, 3, 4, 5, 7]
    assert list(df.columns) == ["design_id", *PARAM_NAMES, *METRIC_NAMES, "valid", "failure"]
    assert df["failure"].dtype == FAILURE_DTYPE
    assert df["failure"].tolist() == ["ok", "ok", "ok", "fell", "ok", "ok", "ok"]
    sub = load(fake_dir, columns=["cost", "failure"])
    assert list(sub.columns) == ["design_id", "cost", "failure"]
    with pytest.raises(ValueError, match="unknown column"):
        load(fake_dir, columns=["nope"])
    assert load_manifest(fake_dir)["axes"] == ["l3"]
    assert not list(fake_dir.rglob("*.tmp"))


def test_counts_from_metadata(fake_dir: Path) -> None:
    counts = results.failure_counts(fake_dir)
    assert counts["rows"] == 7 and counts["chunks"] == 2 and counts["invalid"] == 2
    assert counts["failures"]["ok"] == 6 and counts["failures"]["fell"] == 1
    assert store.done_chunks(fake_dir) == {0, 1}


def test_top_designs_streams_chunks(fake_dir: Path) -> None:
    top = top_designs(fake_dir, 3)
    assert top["design_id"].tolist() == [1, 5, 0]
    assert top_designs(fake_dir, 2, ascending=False)["design_id"].tolist() == [2, 4]
    assert top_designs(fake_dir, 1, ascending=False, ok_only=False)["design_id"].tolist() == [3]
    with pytest.raises(ValueError, match="unknown column"):
        top_designs(fake_dir, 3, by="nope")


def test_not_a_results_directory(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="not a sweep results directory"):
        load(tmp_path)


def test_write_table_is_atomic(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = store.chunk_path(tmp_path, 3)

    def boom(table: object, where: object) -> None:
        Path(where).write_bytes(b"partial")
        raise OSError("disk full")

    monkeypatch.setattr(store.pq, "write_table", boom)
    with pytest.raises(OSError, match="disk full"):
        store.write_table(store.pa.table({"a": [1]}), path)
    assert not path.exists() and not list(path.parent.iterdir())


def test_json_manifest_atomic(tmp_path: Path) -> None:
    store.write_json({"a": 1}, tmp_path / "m.json")
    assert json.loads((tmp_path / "m.json").read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]


def test_process_shares_cover_every_chunk_once() -> None:
    items = list(range(11))
    shares = [share(items, ProcessInfo(i, 3)) for i in range(3)]
    assert sorted(sum(shares, [])) == items
    assert shares[1] == [1, 4, 7, 10]
    assert ProcessInfo(0, 1).label == "" and ProcessInfo(2, 4).label == "p2/4"


def test_results_frame_dtypes_match_load(fake_dir: Path) -> None:
    df = load(fake_dir)
    assert df["design_id"].dtype == np.int64
    assert all(df[c].dtype == np.float64 for c in METRIC_NAMES)
    assert isinstance(df, pd.DataFrame)


def test_invalid_mask_agrees_with_validate_design() -> None:
    rng = np.random.default_rng(0)
    n = 60
    cols = {"l3": rng.uniform(-0.2, 1.5, n), "c3": rng.uniform(0.0, 0.8, n),
            "I4": rng.uniform(-0.05, 0.2, n), "tau_max_rotator": rng.choice([np.inf, 2.0, -1], n),
            "phi0": rng.uniform(-4.0, 4.0, n)}
    bad, _ = invalid_mask(cols, make_design())
    for i in range(n):
        try:
            make_design({k: float(v[i]) for k, v in cols.items()})
            valid = True
        except ValueError:
            valid = False
        assert bad[i] == (not valid), {k: v[i] for k, v in cols.items()}
    assert 0 < bad.sum() < n


def test_auto_chunk_evens_out_chunks() -> None:
    import jax

    from strider_jax import Config
    from strider_jax.sweep import auto_chunk

    cpu = jax.devices("cpu")[:1]
    cap = auto_chunk(cpu, Config(contact="lenient"))
    assert cap & (cap - 1) == 0  # a power of two
    assert auto_chunk(cpu, Config(contact="lenient"), n_designs=10) == 10
    chunk = auto_chunk(cpu, Config(contact="lenient"), n_designs=4 * cap + 3)
    assert chunk <= cap and -(-(4 * cap + 3) // chunk) == 5
    assert 5 * chunk - (4 * cap + 3) < 5  # the padded last chunk wastes < 1 design/chunk
