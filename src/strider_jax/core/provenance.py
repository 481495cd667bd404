"""Which code wrote a result: the package version, in a git checkout the commit, and
everywhere the id of the package's source tree.

Host-only and light (no JAX): ``strider --version``, the sweep's manifest and run records,
and every ``--json`` output and JSON file the CLI writes record :func:`provenance`.
"""

from __future__ import annotations

import functools
import hashlib
import subprocess
from pathlib import Path
from typing import Any

__all__ = ["GIT_TIMEOUT_S", "git_commit", "git_dirty", "provenance", "source_tree",
           "version_line"]

GIT_TIMEOUT_S = 2.0
"""Longest wait for ``git rev-parse HEAD`` [s]; past it the commit is unknown (None)."""


def _git(root: Path, *args: str) -> str | None:
    try:
        done = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


@functools.cache
def _checkout() -> Path | None:
    """The git checkout this package runs from (``<root>/src/strider_jax``), else None."""
    import strider_jax

    root = Path(strider_jax.__file__).resolve().parent.parent.parent
    if not (root / "pyproject.toml").is_file():
        return None
    top = _git(root, "rev-parse", "--show-toplevel")
    return root if top is not None and Path(top).resolve() == root else None


@functools.cache
def git_commit() -> str | None:
    """The commit of the checkout this package runs from (``git rev-parse HEAD``); None
    outside a git checkout of this project (an installed wheel, a package folder inside
    some other repository), without git, or past :data:`GIT_TIMEOUT_S`."""
    root = _checkout()
    return None if root is None else (_git(root, "rev-parse", "HEAD") or None)


@functools.cache
def git_dirty() -> bool | None:
    """Whether the checkout's tracked files under ``src/`` differ from :func:`git_commit`
    (None where that is None)."""
    root = _checkout()
    if root is None or git_commit() is None:
        return None
    status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", "src")
    return None if status is None else bool(status)


@functools.cache
def source_tree() -> str | None:
    """The git tree id of the package's sources as they are on disk: every file under the
    package folder but ``__pycache__`` and compiled ``*.py[cod]`` files, hashed as git hashes
    a tree (``sha1("tree <size>\\0" + entries)``, each entry ``<mode> <name>\\0<20-byte
    id>`` sorted by name with a folder's name read as ``name/``; a file's id
    ``sha1("blob <size>\\0" + bytes)``, mode 100644, 100755 if executable, 120000 for a
    symbolic link, whose blob is its target). None where a file cannot be read.

    For a checkout of commit ``C`` without changes it is ``git rev-parse C:src/strider_jax``,
    so it names the code where the commit cannot: a copy whose git metadata is stale or
    missing (a GPU machine's copy of a working tree, an installed package); ``git log`` and
    ``git rev-parse`` of each commit find the one it came from."""
    import strider_jax

    try:
        return _tree_id(Path(strider_jax.__file__).resolve().parent)
    except OSError:
        return None


def _blob(data: bytes) -> bytes:
    return hashlib.sha1(b"blob %d\0" % len(data) + data).digest()


def _tree_id(folder: Path) -> str | None:
    """git's id of the tree of ``folder`` (None for a folder with nothing to track)."""
    entries = []
    for child in folder.iterdir():
        name = child.name.encode()
        if child.is_symlink():
            target = str(child.readlink()).encode()
            entries.append((child.name, b"120000 %s\0" % name + _blob(target)))
        elif child.is_dir():
            sub = None if child.name == "__pycache__" else _tree_id(child)
            if sub is not None:
                entries.append((child.name + "/", b"40000 %s\0" % name + bytes.fromhex(sub)))
        elif child.is_file() and child.suffix not in (".pyc", ".pyo", ".pyd"):
            mode = b"100755" if child.stat().st_mode & 0o100 else b"100644"
            entries.append((child.name, mode + b" %s\0" % name + _blob(child.read_bytes())))
    if not entries:
        return None
    body = b"".join(entry for _, entry in sorted(entries))
    return hashlib.sha1(b"tree %d\0" % len(body) + body).hexdigest()


def provenance() -> dict[str, Any]:
    """``{"strider_jax": version, "commit": commit or None, "dirty": bool or None,
    "source": source_tree()}``."""
    from strider_jax import __version__

    return {"strider_jax": __version__, "commit": git_commit(), "dirty": git_dirty(),
            "source": source_tree()}


def version_line() -> str:
    """What ``strider --version`` prints: ``strider_jax 0.1.0 (commit 0123456789ab)``."""
    p = provenance()
    where = (f" (commit {p['commit'][:12]}{', modified' if p['dirty'] else ''})"
             if p["commit"] else "")
    return f"strider_jax {p['strider_jax']}{where}"
