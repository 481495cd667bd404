"""Batch sizes that compiled programs share: padding a batch on the host.

Every jitted program compiles once per input shape; on the 2-core CPU a new batch size of
the kernel engine's release-state and metric programs, or of the robust problem's
design-copy and aggregation programs, costs about 2 s. A caller whose batch size varies
(the refinement's finite differences follow the starts still in need; the valid sampler's
rounds; a sweep's last chunk) pads its rows to :func:`padded_size`, runs, and takes its
rows back (:func:`pad_rows`, :func:`take_rows`). The padding is done in NumPy, on the host:
eager JAX slicing and concatenation would compile per shape themselves.
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np

__all__ = ["PAD_STEP", "pad_rows", "padded_size", "take_rows"]

PAD_STEP = 1 << 16
"""Above this many rows, batches are padded to a multiple of it (below, to a power of two,
at least 16)."""


def padded_size(n: int) -> int:
    """The padded batch size for ``n`` rows: the next power of two (at least 16) up to
    :data:`PAD_STEP`, else the next multiple of it (at most 6 % more rows)."""
    if n <= PAD_STEP:
        return max(16, 1 << max(0, n - 1).bit_length())
    return -(-n // PAD_STEP) * PAD_STEP


def _pad(x: Any, m: int) -> np.ndarray:
    x = np.asarray(x)
    n = x.shape[0]
    if n == m:
        return x
    if n == 0:
        return np.zeros((m, *x.shape[1:]), x.dtype)
    return np.concatenate([x, np.broadcast_to(x[:1], (m - n, *x.shape[1:]))])


def pad_rows(tree: Any, m: int) -> Any:
    """Every leaf of ``tree`` (leading axis n <= m) as a host array of ``m`` rows, rows
    ``n..m-1`` copies of row 0 (zeros where n = 0)."""
    return jax.tree.map(lambda x: _pad(x, m), tree)


def take_rows(tree: Any, n: int) -> Any:
    """The first ``n`` rows of every leaf of ``tree``, as host arrays."""
    return jax.tree.map(lambda x: np.asarray(x)[:n], tree)
