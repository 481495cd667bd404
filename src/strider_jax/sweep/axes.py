"""Sweep axes and sampled blocks, and the map from design ids to parameter values.

Crossed axes (``[axes]`` in a spec) each hold the values of one design parameter:

* linspace: ``{start, stop, num}``, ``num`` evenly spaced values (``scale = "log"``:
  geometrically spaced);
* values: ``{values = [...]}`` or a bare list, taken as given;
* random: ``{random = "uniform" | "log-uniform", low, high, n, seed}``, ``n`` values drawn
  once with ``numpy.random.default_rng(seed)`` (a crossed factor, like a grid axis).

A sampled block (``[sample]``) draws ``n`` points jointly over several parameters:
``method = "random"`` (independent uniform), ``"sobol"`` (scrambled Sobol',
``scipy.stats.qmc.Sobol``) or ``"lhs"`` (``scipy.stats.qmc.LatinHypercube``), each
parameter mapped from the unit interval to ``[low, high]`` linearly or, with
``scale = "log"``, as ``exp(log low + u (log high - log low))``.

The design set is the Cartesian product (sample point, axis 1, ..., axis K) in C order:
the sample index varies slowest and the last axis fastest, so design id

$$i = ((s\\, n_1 + a_1)\\, n_2 + a_2) \\cdots n_K + a_K.$$

:class:`DesignSpace` turns any id range into columns on the fly; random and Sobol' points
are generated per range (never all at once), Latin hypercube points once per sweep
(their strata need ``n`` up front, so ``n`` is capped at :data:`MAX_LHS`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from strider_jax.sweep._checks import SpecError, check_keys, choice, integer, number

__all__ = [
    "GridAxis",
    "SampleParam",
    "SampleBlock",
    "DesignSpace",
    "parse_axis",
    "parse_sample",
    "MAX_AXIS_VALUES",
    "MAX_LHS",
    "MAX_SOBOL",
    "VALID_KEYS",
    "ValidSampling",
    "parse_valid",
]

MAX_AXIS_VALUES = 10_000_000
MAX_LHS = 10_000_000
MAX_SOBOL = 2**30
MAX_RANDOM = 10**12
_RANDOM_BLOCK = 2**16


VALID_KEYS = ("round", "start", "distance", "explore")
"""Keys of ``[sample]`` that only ``method = "valid"`` takes."""


@dataclass(frozen=True)
class ValidSampling:
    """The ``method = "valid"`` settings of ``[sample]``.

    Attributes:
        round: designs per round (one chunk), divides ``n``.
        start: the Sobol' start set, a multiple of ``round`` in ``[round, n]``.
        distance: designs closer than this in the unit box count once, in (0, 0.5].
        explore: fraction of each later round drawn from further Sobol' points, in [0, 1).
    """

    round: int = 128
    start: int = 256
    distance: float = 0.02
    explore: float = 0.0625

    def table(self) -> dict[str, Any]:
        """As JSON types (hashed)."""
        return {"round": self.round, "start": self.start, "distance": self.distance,
                "explore": self.explore}


def parse_valid(raw: Mapping[str, Any], n: int, where: str = "sample") -> ValidSampling:
    """The valid-method keys of a ``[sample]`` table with budget ``n``.

    Raises:
        SpecError: a value outside its range (named, with the range).
    """
    default = ValidSampling()
    rnd = integer(raw.get("round", min(default.round, n)), f"{where}.round", 1, n)
    if n % rnd:
        raise SpecError(f"{where}.round = {rnd} is invalid; it must divide {where}.n = {n}")
    start = integer(raw.get("start", min(default.start, n)), f"{where}.start", rnd, n)
    if start % rnd:
        raise SpecError(f"{where}.start = {start} is invalid; allowed: a multiple of "
                        f"{where}.round = {rnd} in [{rnd}, {n}]")
    distance = number(raw.get("distance", default.distance), f"{where}.distance")
    if not 0.0 < distance <= 0.5:
        raise SpecError(f"{where}.distance = {distance!r} is invalid; allowed range (0, 0.5]")
    explore = number(raw.get("explore", default.explore), f"{where}.explore")
    if not 0.0 <= explore < 1.0:
        raise SpecError(f"{where}.explore = {explore!r} is invalid; allowed range [0, 1)")
    return ValidSampling(round=rnd, start=start, distance=distance, explore=explore)


@dataclass(frozen=True, eq=False)
class GridAxis:
    """One crossed axis.

    Attributes:
        name: the design parameter it sets.
        kind: ``"linspace"``, ``"values"`` or ``"random"``.
        values: the parameter values in order, (n,) float64, in the parameter's unit.
        table: the normalised definition (JSON types), as hashed and stored in the manifest.
    """

    name: str
    kind: str
    values: np.ndarray
    table: dict[str, Any]

    @property
    def size(self) -> int:
        """Number of values."""
        return len(self.values)


@dataclass(frozen=True)
class SampleParam:
    """One parameter of a sampled block: ``[low, high]`` with a linear or log scale."""

    name: str
    low: float
    high: float
    scale: str

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map unit-interval samples ``u`` (m,) to parameter values (m,)."""
        if self.scale == "log":
            lo, hi = math.log(self.low), math.log(self.high)
            return np.exp(lo + u * (hi - lo))
        return self.low + u * (self.high - self.low)


@dataclass(frozen=True)
class SampleBlock:
    """``n`` points drawn jointly over ``params`` by ``method`` with ``seed``."""

    method: str
    n: int
    seed: int
    params: tuple[SampleParam, ...]
    valid: Any = None  # method "valid": its ValidSampling settings (sweep/sampling.py)

    @property
    def table(self) -> dict[str, Any]:
        """The normalised definition (JSON types)."""
        out = {
            "method": self.method, "n": self.n, "seed": self.seed,
            "params": {p.name: {"low": p.low, "high": p.high, "scale": p.scale}
                       for p in self.params},
        }
        if self.valid is not None:
            out["valid"] = self.valid.table()
        return out


def _ordered_range(low: float, high: float, where: str, lo_key: str, hi_key: str,
                   log: bool, allow_equal: bool) -> None:
    if low > high:
        raise SpecError(f"{where}: inverted range, {lo_key} = {low:g} > {hi_key} = {high:g}")
    if low == high and not allow_equal:
        raise SpecError(f"{where}: empty range, {lo_key} = {hi_key} = {low:g}")
    if log and low <= 0.0:
        raise SpecError(f"{where}: scale 'log' needs {lo_key} > 0, got {low:g}")


_FORMS = "{values = [...]}, {start, stop, num[, scale]} or {random, low, high, n[, seed]}"


def _form_keys(raw: Mapping[str, Any], where: str, allowed: tuple[str, ...],
               required: tuple[str, ...] = ()) -> None:
    """:func:`check_keys` for the axis form guessed from ``raw``'s keys; an unknown key's
    message names all three forms (a ``{start, stop, n}`` is not the random form's ``n``)."""
    try:
        check_keys(raw, where, allowed, required)
    except SpecError as error:
        raise SpecError(f"{error} (an axis is one of {_FORMS})") from None


def parse_axis(name: str, raw: Any, where: str, allow_inf: bool = False) -> GridAxis:
    """Parse one ``[axes]`` entry.

    Args:
        name: the parameter name (the key).
        raw: the TOML value: a list, or a table of one of the three forms.
        where: key path for error messages (``"axes.l3"``).
        allow_inf: accept ``inf`` among explicit values (torque limits).

    Raises:
        SpecError: an unknown or missing key, ``num < 1``, an inverted or empty range, an
            empty value list, a non-integer seed, or too many values.
    """
    if isinstance(raw, list):
        raw = {"values": raw}
    if not isinstance(raw, Mapping):
        raise SpecError(f"{where} must be a table or a list of values, got {raw!r}")
    forms = {"values": "values" in raw, "linspace": bool({"start", "stop", "num"} & set(raw)),
             "random": "random" in raw}
    kinds = [k for k, present in forms.items() if present]
    if len(kinds) != 1:
        raise SpecError(
            f"{where}: give exactly one of {{values = [...]}}, {{start, stop, num}} or "
            f"{{random = 'uniform' | 'log-uniform', low, high, n, seed}}; got keys "
            f"{', '.join(raw) or 'none'}"
        )
    kind = kinds[0]
    if kind == "values":
        _form_keys(raw, where, ("values",))
        items = raw["values"]
        if not isinstance(items, list) or not items:
            raise SpecError(f"{where}.values must be a non-empty list of numbers, got {items!r}")
        if len(items) > MAX_AXIS_VALUES:
            raise SpecError(f"{where}.values has {len(items)} entries; at most {MAX_AXIS_VALUES}")
        values = np.array([number(v, f"{where}.values[{i}]", allow_inf)
                           for i, v in enumerate(items)], dtype=np.float64)
        seen: dict[float, int] = {}
        for j, value in enumerate(values.tolist()):  # a repeat simulates designs twice
            if value in seen:
                raise SpecError(f"{where}.values[{j}] = {items[j]!r} repeats "
                                f"{where}.values[{seen[value]}]; give each value once")
            seen[value] = j
        table: dict[str, Any] = {"values": values.tolist()}
    elif kind == "linspace":
        _form_keys(raw, where, ("start", "stop", "num", "scale"), ("start", "stop", "num"))
        start = number(raw["start"], f"{where}.start")
        stop = number(raw["stop"], f"{where}.stop")
        num = integer(raw["num"], f"{where}.num", 1, MAX_AXIS_VALUES)
        scale = choice(raw.get("scale", "linear"), f"{where}.scale", ("linear", "log"))
        _ordered_range(start, stop, where, "start", "stop", scale == "log", num == 1)
        if num == 1 and start != stop:
            raise SpecError(f"{where}: num = 1 gives start = {start:g} only and drops stop = "
                            f"{stop:g}; give stop = start, num >= 2, or values = [{start:g}]")
        space = np.geomspace if scale == "log" else np.linspace
        values = space(start, stop, num, dtype=np.float64)
        table = {"start": start, "stop": stop, "num": num, "scale": scale}
    else:
        _form_keys(raw, where, ("random", "low", "high", "n", "seed"),
                   ("random", "low", "high", "n"))
        dist = choice(raw["random"], f"{where}.random", ("uniform", "log-uniform"))
        low = number(raw["low"], f"{where}.low")
        high = number(raw["high"], f"{where}.high")
        _ordered_range(low, high, where, "low", "high", dist == "log-uniform", False)
        n = integer(raw["n"], f"{where}.n", 1, MAX_AXIS_VALUES)
        seed = integer(raw.get("seed", 0), f"{where}.seed", 0)
        u = np.random.default_rng(seed).random(n)
        param = SampleParam(name, low, high, "log" if dist == "log-uniform" else "linear")
        values = param.from_unit(u)
        table = {"random": dist, "low": low, "high": high, "n": n, "seed": seed}
    return GridAxis(name=name, kind=kind, values=values, table=table)


def parse_sample(raw: Any, where: str = "sample") -> SampleBlock:
    """Parse the ``[sample]`` table (``method``, ``n``, ``seed``, ``[sample.params]``).

    Raises:
        SpecError: an unknown or missing key, an unknown method, ``n < 1`` (or above the
            method's cap), a non-integer seed, no parameters, or an inverted, empty or
            non-positive-log range.
    """
    check_keys(raw, where, ("method", "n", "seed", "params", *VALID_KEYS),
               ("method", "n", "params"))
    method = choice(raw["method"], f"{where}.method", ("random", "sobol", "lhs", "valid"))
    if method != "valid" and set(VALID_KEYS) & set(raw):
        key = sorted(set(VALID_KEYS) & set(raw))[0]
        raise SpecError(f"{where}.{key} is a key of method = \"valid\" only (method is "
                        f"{method!r})")
    cap = {"random": MAX_RANDOM, "sobol": MAX_SOBOL, "lhs": MAX_LHS, "valid": MAX_SOBOL}[method]
    n = integer(raw["n"], f"{where}.n", 1, cap)
    seed = integer(raw.get("seed", 0), f"{where}.seed", 0)
    params_raw = raw["params"]
    if not isinstance(params_raw, Mapping) or not params_raw:
        raise SpecError(f"{where}.params must be a non-empty table of NAME = [low, high]")
    params = []
    for name, spec in params_raw.items():
        at = f"{where}.params.{name}"
        if isinstance(spec, list):
            if len(spec) != 2:
                raise SpecError(f"{at} must be [low, high] or {{low, high, scale}}, got {spec!r}")
            spec = {"low": spec[0], "high": spec[1]}
        check_keys(spec, at, ("low", "high", "scale"), ("low", "high"))
        low = number(spec["low"], f"{at}.low")
        high = number(spec["high"], f"{at}.high")
        scale = choice(spec.get("scale", "linear"), f"{at}.scale", ("linear", "log"))
        _ordered_range(low, high, at, "low", "high", scale == "log", False)
        params.append(SampleParam(name, low, high, scale))
    valid = parse_valid(raw, n, where) if method == "valid" else None
    return SampleBlock(method=method, n=n, seed=seed, params=tuple(params), valid=valid)


class _UnitSampler:
    """Unit-cube points ``[start, stop)`` of one sampled block, (m, d) float64."""

    def __init__(self, block: SampleBlock) -> None:
        self.block = block
        self.d = len(block.params)
        self._cache: tuple[Any, np.ndarray] | None = None
        self._engine: Any = None
        self._position = 0

    def points(self, start: int, stop: int) -> np.ndarray:
        method = self.block.method
        if method == "valid":
            raise ValueError("a [sample] method = \"valid\" block has no fixed points: its "
                             "designs come from strider_jax.sweep.sampling.run_valid_sweep")
        if method == "random":
            return self._random(start, stop)
        if method == "sobol":
            return self._sobol(start, stop)
        return self._lhs()[start:stop]

    def _random(self, start: int, stop: int) -> np.ndarray:
        # point j comes from sub-block j // B of a generator seeded (seed, j // B), so any
        # range is reproducible whatever the chunking
        out = np.empty((stop - start, self.d))
        j = start
        while j < stop:
            b = j // _RANDOM_BLOCK
            if self._cache is None or self._cache[0] != b:
                rng = np.random.default_rng([self.block.seed, b])
                self._cache = (b, rng.random((_RANDOM_BLOCK, self.d)))
            lo = j - b * _RANDOM_BLOCK
            take = min(stop - j, _RANDOM_BLOCK - lo)
            out[j - start:j - start + take] = self._cache[1][lo:lo + take]
            j += take
        return out

    def _sobol(self, start: int, stop: int) -> np.ndarray:
        from scipy.stats import qmc

        if self._engine is None or start < self._position:
            self._engine = qmc.Sobol(self.d, scramble=True, rng=self.block.seed)
            self._position = 0
        if start > self._position:
            self._engine.fast_forward(start - self._position)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            pts = self._engine.random(stop - start)
        self._position = stop
        return pts

    def _lhs(self) -> np.ndarray:
        if self._cache is None:
            from scipy.stats import qmc

            engine = qmc.LatinHypercube(self.d, rng=self.block.seed)
            self._cache = ("lhs", engine.random(self.block.n))
        return self._cache[1]


class DesignSpace:
    """The ordered design set of a spec: ids ``0..n-1`` -> parameter columns.

    Args:
        axes: the crossed axes, in order.
        sample: the sampled block, or None.
    """

    def __init__(self, axes: tuple[GridAxis, ...], sample: SampleBlock | None) -> None:
        self.axes = axes
        self.sample = sample
        self.shape: tuple[int, ...] = ((sample.n,) if sample else ()) + tuple(
            a.size for a in axes)
        self.n: int = math.prod(self.shape)
        self._sampler = _UnitSampler(sample) if sample else None

    @property
    def names(self) -> tuple[str, ...]:
        """Swept parameter names: the sampled ones, then the axes."""
        sampled = tuple(p.name for p in self.sample.params) if self.sample else ()
        return sampled + tuple(a.name for a in self.axes)

    def columns(self, start: int, stop: int) -> dict[str, np.ndarray]:
        """Values of every swept parameter for designs ``start..stop-1``.

        Returns:
            ``{name: (stop - start,) float64}``.
        """
        if not 0 <= start <= stop <= self.n:
            raise ValueError(f"design range [{start}, {stop}) outside [0, {self.n})")
        ids = np.arange(start, stop, dtype=np.int64)
        index = np.unravel_index(ids, self.shape) if len(ids) else [ids] * len(self.shape)
        cols: dict[str, np.ndarray] = {}
        k = 0
        if self._sampler is not None:
            s = index[0]
            lo, hi = (int(s[0]), int(s[-1]) + 1) if len(s) else (0, 0)
            pts = self._sampler.points(lo, hi)[s - lo]
            for j, p in enumerate(self.sample.params):
                cols[p.name] = p.from_unit(pts[:, j])
            k = 1
        for axis, idx in zip(self.axes, index[k:], strict=True):
            cols[axis.name] = axis.values[idx]
        return cols
