"""A newcomer's first commands: --version, provenance, bad input answered before JAX loads,
the README's Python quick start.

The CLI checks run in a fresh interpreter (this process already holds JAX) and assert on
``sys.modules``, not on time: what makes an error or ``--version`` slow is loading JAX.
"""

from __future__ import annotations

import ast
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"


def _probe(code: str, pythonpath: Path = SRC, cwd: Path | None = None) -> dict:
    """Run ``code`` in a fresh interpreter; it sets ``out`` (a dict), printed as JSON with
    ``jax_loaded``."""
    probe = (f"import json, sys\nout = {{}}\n{code}\n"
             "out['jax_loaded'] = 'jax' in sys.modules\nprint(json.dumps(out))")
    env = {**os.environ, "PYTHONPATH": str(pythonpath), "STRIDER_JAX_CACHE": "off"}
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          env=env, cwd=cwd, timeout=120, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def _cli(args: list[str]) -> str:
    """``main(args)`` in the probe: its exit status and stderr."""
    return (
        "import contextlib, io\nfrom strider_jax.cli import main\n"
        "err, std = io.StringIO(), io.StringIO()\n"
        "with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):\n"
        "    try:\n"
        f"        out['rc'] = main({args!r})\n"
        "    except SystemExit as stop:\n"
        "        out['rc'] = stop.code\n"
        "out['err'] = err.getvalue(); out['out'] = std.getvalue()"
    )


def test_version_loads_no_jax():
    res = _probe(_cli(["--version"]))
    assert res["rc"] == 0 and not res["jax_loaded"]
    assert res["out"].startswith("strider_jax 0.1.0")
    done = subprocess.run([sys.executable, "-m", "strider_jax", "--version"], capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": str(SRC)}, timeout=60)
    assert done.returncode == 0 and done.stdout == res["out"]
    git = shutil.which("git")
    head = subprocess.run([git, "-C", str(ROOT), "rev-parse", "HEAD"], capture_output=True,
                          text=True) if git else None
    if head is not None and head.returncode == 0:  # a git checkout: the commit is named
        assert f"(commit {head.stdout.strip()[:12]}" in res["out"]


def test_provenance_is_none_outside_a_checkout(tmp_path):
    shutil.copytree(SRC / "strider_jax", tmp_path / "strider_jax",
                    ignore=shutil.ignore_patterns("__pycache__"))
    res = _probe("from strider_jax.core.provenance import provenance\nout.update(provenance())",
                 pythonpath=tmp_path, cwd=tmp_path)
    assert res["commit"] is None and res["dirty"] is None and res["strider_jax"] == "0.1.0"
    assert not res["jax_loaded"]
    # the copy still names its code: the same source tree as this checkout's
    assert res["source"] == _source_tree(SRC) and len(res["source"]) == 40


def _source_tree(pythonpath: Path) -> str:
    return _probe("from strider_jax.core.provenance import source_tree\n"
                  "out['source'] = source_tree()", pythonpath=pythonpath)["source"]


def test_source_tree_is_gits_tree_of_the_package(tmp_path):
    """``source_tree()`` is the tree id git gives the package folder as it is on disk (a
    scratch index and object folder: HEAD, then every file under the folder added), so a
    clean checkout's is ``git rev-parse HEAD:src/strider_jax``."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")

    def run(*args: str, env: dict | None = None) -> str:
        return subprocess.run([git, "-C", str(ROOT), *args], capture_output=True, text=True,
                              env=env, check=True, timeout=60).stdout.strip()

    objects = Path(run("rev-parse", "--absolute-git-dir")) / "objects"
    (tmp_path / "objects").mkdir()
    env = {**os.environ, "GIT_INDEX_FILE": str(tmp_path / "index"),
           "GIT_OBJECT_DIRECTORY": str(tmp_path / "objects"),  # the repository is not written
           "GIT_ALTERNATE_OBJECT_DIRECTORIES": str(objects)}
    run("read-tree", "HEAD", env=env)
    run("add", "-A", "--", "src/strider_jax", env=env)
    assert _source_tree(SRC) == run("write-tree", "--prefix=src/strider_jax/", env=env)


BAD_INPUT = [
    (["simulate", "--set", "l3=-1"], "l3 = -1.0 is invalid"),
    (["simulate", "--set", "c4=2"], "c4 = 2 m lies outside its link"),
    (["simulate", "--set", "nope=1"], "unknown setting 'nope'"),
    (["simulate", "--set", "contact=bogus"], "contact = 'bogus' is invalid"),
    (["sweep", "missing.toml", "--out", "o"], "does not exist"),
    (["sweep", "sweeps/valid_steps.toml", "--out", "o", "--chunk", "0"], "--chunk = 0"),
    (["top", "missing"], "is not a sweep results directory"),
    (["info", "missing"], "is not a sweep results directory"),
    (["report", "missing", "--out", "r.html"], "does not exist"),
    (["plot", "heatmap", "missing", "--x", "l3", "--y", "l4", "--out", "h.png"],
     "does not exist"),
]
"""Bad input of a newcomer's commands, and what the error must say."""


def test_bad_input_is_answered_before_jax_loads():
    """Each command exits 2 naming the problem, writes nothing and never imports JAX (one
    interpreter runs them all, in order; ``jax`` in ``sys.modules`` is read after each)."""
    code = (
        "import contextlib, io\nfrom strider_jax.cli import main\nout['cases'] = []\n"
        f"for args in {[a for a, _ in BAD_INPUT]!r}:\n"
        "    err = io.StringIO()\n"
        "    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):\n"
        "        rc = main(args)\n"
        "    out['cases'].append([rc, err.getvalue(), 'jax' in sys.modules])"
    )
    res = _probe(code, cwd=ROOT)
    for (args, message), (rc, err, jax_loaded) in zip(BAD_INPUT, res["cases"], strict=True):
        assert rc == 2 and message in err, (args, err)
        assert not jax_loaded, f"{args} imported JAX"
    assert not (ROOT / "o").exists()


def _quick_start() -> str:
    text = (ROOT / "README.md").read_text()
    return re.search(r"## Python API.*?```python\n(.*?)```", text, re.S).group(1)


def test_readme_quick_start_is_small_and_public():
    """The README's Python block uses public names only and a batch the CPU runs in seconds
    (it is run as written in the README's documented timing, not here: that compiles)."""
    import strider_jax

    tree = ast.parse(_quick_start())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module == "strider_jax":
            assert {a.name for a in node.names} <= set(strider_jax.__all__)
        if isinstance(node, ast.Attribute) and getattr(node.value, "id", None) == "strider_jax":
            assert node.attr in strider_jax.__all__
    sizes = [n.value.value for n in ast.walk(tree) if isinstance(n, ast.Assign)
             and [getattr(t, "id", None) for t in n.targets] == ["n"]]
    assert sizes and all(0 < s <= 256 for s in sizes)


def test_compilation_cache_before_and_after_jax(tmp_path):
    """Before JAX loads, JAX's environment variables (JAX stays unloaded); after, its
    config; either way every program is cached in ``$STRIDER_JAX_CACHE``."""
    cache = str(tmp_path / "cache")
    read = ("import jax\nout['jax'] = [jax.config.jax_compilation_cache_dir, "
            "jax.config.jax_persistent_cache_min_compile_time_secs, "
            "jax.config.jax_persistent_cache_min_entry_size_bytes]")
    before = ("import os\nos.environ['STRIDER_JAX_CACHE'] = " + repr(cache) + "\n"
              "import strider_jax\nout['path'] = strider_jax.enable_compilation_cache()\n"
              "out['early'] = 'jax' in sys.modules\n" + read)
    after = ("import os, jax\nos.environ['STRIDER_JAX_CACHE'] = " + repr(cache) + "\n"
             "import strider_jax\nout['path'] = strider_jax.enable_compilation_cache()\n" + read)
    first, second = _probe(before), _probe(after)
    assert not first["early"]
    for res in (first, second):
        assert res["path"] == cache and res["jax"] == [cache, 0.0, 0]
