"""Test configuration: float64 for tests only, slow and GPU markers."""

from __future__ import annotations

import os

import jax
import pytest

jax.config.update("jax_enable_x64", True)
# Tests call the CLI's main() in-process, which would turn JAX's persistent compilation cache
# on for the rest of the session (and write to the user's cache); with it on, writing the
# reverse-mode sensitivity program crashed the test process (segfault in JAX 0.10's
# compilation_cache.put_executable_and_time). Tests compile afresh.
os.environ.setdefault("STRIDER_JAX_CACHE", "off")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--runslow", action="store_true", default=False,
                     help="also run tests marked slow")


def _has_gpu() -> bool:
    try:
        return any(d.platform == "gpu" for d in jax.devices())
    except RuntimeError:
        return False


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    skip_slow = pytest.mark.skip(reason="slow: run with --runslow")
    skip_gpu = pytest.mark.skip(reason="no GPU present")
    has_gpu = _has_gpu()
    for item in items:
        if "slow" in item.keywords and not config.getoption("--runslow"):
            item.add_marker(skip_slow)
        if "gpu" in item.keywords and not has_gpu:
            item.add_marker(skip_gpu)
