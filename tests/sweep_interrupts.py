"""Shared test tool: Ctrl-C a sweep in this process right after its first chunk is written."""

from __future__ import annotations

import contextlib
import os
import signal
from collections.abc import Iterator
from pathlib import Path

import pytest

from strider_jax.sweep import results as results_mod


@contextlib.contextmanager
def sigint_after_first_chunk(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """Within the block, writing the first chunk file sends SIGINT to this process."""
    real, calls = results_mod.write_chunk, []

    def write_then_interrupt(table: object, path: Path) -> None:
        real(table, path)
        calls.append(path)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(results_mod, "write_chunk", write_then_interrupt)
    try:
        yield
    finally:
        monkeypatch.setattr(results_mod, "write_chunk", real)
