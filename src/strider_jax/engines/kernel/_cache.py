"""numba's disk cache for the kernel, invalidated by a change of the equations too.

numba keys a cached function on its own source file's stamp only: a change to
:mod:`~strider_jax.engines.kernel.equations`, which the kernels in ``cpu.py`` and ``gpu.py``
call, would load the stale program (a known numba limitation: the cache does not follow
dependencies). :func:`install` registers cache locators, ahead of numba's own, that add a
hash of every source file of this package to the stamp of the functions defined here. It
uses numba's (private) ``CacheImpl._locator_classes``; where that is missing, or no cache
directory is writable, the kernels compile without a disk cache (:data:`CACHE`). numba-cuda
keeps a cache module of its own (``numba.cuda.core.caching``): ``gpu.py`` installs the same
locators there.

Where the cache lives (numba's own rule): ``$NUMBA_CACHE_DIR`` where that is set, else
``__pycache__`` beside ``cpu.py``, else (a read-only install) numba's user-wide cache
directory (``~/.cache/numba``). ``STRIDER_JAX_CACHE`` (the CLI's JAX compilation cache) does
not move or disable it.

Functions a factory makes, one body per mode family, are registered with the family in
their name (:func:`jitable_variant`): numba links cached programs by name, and its names
repeat across processes.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from types import FunctionType
from typing import Any

__all__ = ["CACHE", "install", "jitable_variant", "writable"]

_HERE = Path(__file__).resolve().parent


def _stamp() -> str:
    digest = hashlib.sha256()
    for path in sorted(_HERE.glob("*.py")):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def jitable_variant(fn: FunctionType, variant: str) -> FunctionType:
    """``fn``, one of a factory's bodies, registered (``register_jitable``) with ``variant``
    appended to its qualified name.

    numba names a compiled function by its module, qualified name, argument types and a
    counter that starts anew in every process (``FunctionIdentity._unique_ids``), and links
    the programs it loads from the disk cache by those names. Two bodies of one factory
    compiled in two processes at the same counter value got the same symbol, and a third
    process that loaded both ran the first one loaded for both: the CPU lanes' lift-off
    loop ran the free modes' body after a lenient batch (found 2026-12-25; numba issue
    #10486). With the variant in the name the symbols differ."""
    from numba.extending import register_jitable

    fn.__qualname__ = f"{fn.__qualname__}_{variant}"
    return register_jitable(fn)


def _locator(base: Any, stamp: str) -> Any:
    class KernelLocator(base):
        """``base`` with the package's source hash in the stamp, for this package only."""

        def get_source_stamp(self) -> Any:
            return (super().get_source_stamp(), stamp)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> Any:
            if Path(py_file).resolve().parent != _HERE:
                return None
            return super().from_function(py_func, py_file)

    return KernelLocator


def install(caching: Any = None) -> bool:
    """Register the locators (once) in numba's cache module ``caching`` (default
    ``numba.core.caching``; numba-cuda has its own, ``numba.cuda.core.caching``); False where
    its cache API is not as expected or no cache directory is writable (:func:`writable`)."""
    try:
        if caching is None:
            from numba.core import caching
        classes = caching.CacheImpl._locator_classes
        bases = tuple(getattr(caching, name, None) or getattr(caching, f"_{name}")
                      for name in ("UserProvidedCacheLocator", "InTreeCacheLocator",
                                   "UserWideCacheLocator"))
    except (ImportError, AttributeError):
        return False
    if not any(getattr(c, "__name__", "") == "KernelLocator" for c in classes):
        stamp = _stamp()
        classes[:0] = [_locator(base, stamp) for base in bases]
    return writable(classes)


def writable(classes: Any) -> bool:
    """Whether one of numba's cache ``classes`` finds a writable cache directory for this
    package's functions. Where none does, ``cache=True`` would make numba raise ("no
    locator available") as the kernels are defined, so they compile without a disk cache
    instead (a read-only install with no writable home)."""
    return any(cls.from_function(_stamp, str(_HERE / "cpu.py")) is not None
               for cls in classes)


CACHE = install()
"""Whether the kernels may use numba's disk cache."""
