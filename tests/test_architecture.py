"""Import boundaries of the package (``docs/architecture.md``).

Each import check runs in a fresh interpreter (``sys.modules`` of the test process already
holds JAX): the independent reference, the plots, the CLI and the other host-only modules
load no JAX, ``strider --help`` loads neither JAX nor pandas, and the metrics and tables do
not import the integrator. Static checks read the source with ``ast``: the module import
graph has no cycle, no layer imports a higher one (:data:`LAYERS`), and the simulation
settings' key list is written once.
"""

from __future__ import annotations

import ast
import json
import os
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src"
PACKAGE = SRC / "strider_jax"


def _loaded_after(code: str) -> set[str]:
    """Top-level modules and ``strider_jax`` submodules in ``sys.modules`` after ``code``."""
    probe = (f"{code}\nimport json, sys\n"
             "print(json.dumps(sorted(m for m in sys.modules if '.' not in m "
             "or m.startswith('strider_jax'))))")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(SRC), *filter(None, [os.environ.get("PYTHONPATH")])])}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         env=env, timeout=120, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


LAYERS: dict[str, int] = {
    "strider_jax.core": 0,
    "strider_jax.physics": 1,
    "strider_jax.engines": 2,
    "strider_jax.physics.simulate": 3,
    "strider_jax.tables": 4,
    "strider_jax.robust": 4,
    "strider_jax.sweep": 5,
    "strider_jax.refine": 6,
    "strider_jax.analysis": 7,
    "strider_jax.crosscheck": 7,
    "strider_jax.plots": 8,
    "strider_jax.report": 9,
    "strider_jax.cli": 10,
}
"""Layer of each package (the longest prefix wins), lowest first, as docs/architecture.md:
a module imports only modules of its own or a lower layer. ``physics.simulate`` sits
above the engines it dispatches to; ``reference`` stands apart (see below)."""

HOST_ONLY = (
    "strider_jax.core.params", "strider_jax.core.settings", "strider_jax.core.config",
    "strider_jax.core.failure", "strider_jax.core.names", "strider_jax.tables.masks",
    "strider_jax.tables.frames", "strider_jax.tables.kinematics", "strider_jax.sweep",
    "strider_jax.sweep.spec", "strider_jax.sweep.axes", "strider_jax.sweep.store",
    "strider_jax.sweep.results", "strider_jax.sweep.summary", "strider_jax.sweep.estimate",
    "strider_jax.refine",
    "strider_jax.refine.files", "strider_jax.robust.tolerances", "strider_jax.robust.settings",
    "strider_jax.analysis.studies", "strider_jax.analysis.compare", "strider_jax.report.page",
)
"""Modules that parse, read or write tables and settings: importing one loads no JAX."""


def _module_files() -> dict[str, Path]:
    """``{dotted module name: file}`` of every module of the package (no ``__main__``)."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        if path.name == "__main__.py":
            continue
        parts = list(path.relative_to(SRC).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """The package modules that ``name`` imports anywhere (functions included, outside
    ``TYPE_CHECKING``); ``from package import sub`` counts as the submodule."""
    tree = ast.parse(path.read_text())
    guarded = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
               and "TYPE_CHECKING" in ast.unparse(node.test) for n in ast.walk(node)}
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if id(node) in guarded:
            continue
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                head = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join([*head, *filter(None, [node.module])])
            out |= {f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                    for a in node.names}
    return {m for m in out if m in known and m != name}


def _graph() -> dict[str, set[str]]:
    files = _module_files()
    return {name: _imports(name, path, set(files)) for name, path in files.items()}


def _layer(module: str) -> int | None:
    prefixes = [p for p in LAYERS if module == p or module.startswith(p + ".")]
    return LAYERS[max(prefixes, key=len)] if prefixes else None


def _modules(subpackage: str) -> list[str]:
    """The subpackage and its modules (``__main__`` runs the program when imported)."""
    path = PACKAGE / subpackage
    return [f"strider_jax.{subpackage}"] + sorted(
        f"strider_jax.{subpackage}.{m.name}" for m in pkgutil.iter_modules([str(path)])
        if m.name != "__main__")


def test_bare_package_import_loads_no_jax():
    loaded = _loaded_after("import strider_jax; assert strider_jax.__version__")
    assert "jax" not in loaded and "strider_jax.physics.simulate" not in loaded


def test_lazy_names_resolve():
    loaded = _loaded_after(
        "import strider_jax\n"
        "from strider_jax import simulate, Solution, METRIC_NAMES, load\n"
        "import strider_jax.physics.simulate\n"
        "assert callable(simulate) and strider_jax.simulate is simulate\n"
        "assert set(strider_jax.__all__) - {'__version__'} <= set(dir(strider_jax))\n"
        "assert len(METRIC_NAMES) > 20 and Solution.__module__ == 'strider_jax.core.types'")
    assert "jax" in loaded


def test_reference_loads_no_jax():
    loaded = _loaded_after(
        "import strider_jax.reference as r\n"
        "q0 = r.initial_pose(r.resolve_params({}))\n"
        "assert q0 is not None and q0.shape == (4,)")
    assert "jax" not in loaded
    assert not {m for m in loaded if m.startswith("strider_jax.")} - {
        m for m in loaded if m.startswith("strider_jax.reference")}


@pytest.mark.parametrize("module", _modules("plots") + _modules("cli"))
def test_plots_and_cli_import_no_jax(module):
    assert "jax" not in _loaded_after(f"import {module}")


def test_table_masks_import_no_jax_and_agree_with_the_metrics():
    loaded = _loaded_after(
        "from strider_jax.tables.masks import MARGIN_NAMES\n"
        "assert len(MARGIN_NAMES) == 7")
    assert "jax" not in loaded
    from strider_jax.core.names import MARGIN_NAMES
    from strider_jax.core.types import MARGIN_NAMES as TYPES_MARGIN_NAMES
    assert MARGIN_NAMES == TYPES_MARGIN_NAMES


def test_cli_help_loads_no_jax_or_pandas():
    loaded = _loaded_after(
        "import contextlib, io\n"
        "from strider_jax.cli import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit as stop:\n"
        "        assert stop.code == 0\n"
        "assert 'simulate' in out.getvalue()")
    assert "jax" not in loaded and "pandas" not in loaded


@pytest.mark.parametrize("module", ["strider_jax.physics.metrics", "strider_jax.tables.frames"])
def test_metrics_and_tables_do_not_import_the_integrator(module):
    loaded = _loaded_after(f"import {module}")
    assert ("strider_jax.physics.integrate" not in loaded
            and "strider_jax.physics.modes" not in loaded)


def test_refine_loads_its_robust_module_on_first_use():
    loaded = _loaded_after(
        "import strider_jax.refine as refine\n"
        "import sys\n"
        "assert 'strider_jax.refine.robust' not in sys.modules\n"
        "assert 'strider_jax.refine.constrained' not in sys.modules\n"
        "from strider_jax.refine import robust\n"
        "assert set(refine._ROBUST_NAMES) == set(robust.__all__)\n"
        "assert all(getattr(refine, n) is getattr(robust, n) for n in robust.__all__)\n"
        "assert set(refine.__all__) <= set(dir(refine)) | set(refine._ROBUST_NAMES)"
        " | {'convergence_figure'}")
    assert "strider_jax.refine.robust" in loaded and "strider_jax.refine_robust" not in loaded


def test_no_import_cycles():
    """Tarjan's strongly connected components of the import graph: all of size one."""
    graph = _graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    assert not cycles


def test_no_layer_imports_a_higher_one():
    graph = _graph()
    assert all(_layer(m) is not None for m in graph if m.count(".") and not m.startswith(
        "strider_jax.reference")), "a package without a layer in LAYERS"
    upward = sorted(f"{m} -> {t}" for m, targets in graph.items() for t in targets
                    if _layer(m) is not None and _layer(t) is not None
                    and _layer(t) > _layer(m))
    assert not upward


@pytest.mark.parametrize("module", HOST_ONLY)
def test_host_only_modules_import_no_jax(module):
    assert "jax" not in _loaded_after(f"import {module}")


def test_reading_results_loads_no_jax():
    """``strider_jax.load`` (``strider info``, ``strider top``) reads Parquet without JAX."""
    loaded = _loaded_after("from strider_jax import load\n"
                           "from strider_jax.sweep import top_designs, failure_counts\n"
                           "assert callable(load)")
    assert "jax" not in loaded and "strider_jax.sweep.kernel" not in loaded


def test_the_settings_keys_are_written_once():
    """Only ``core/config.py`` lists the simulation settings' names (``dt``, ``t_max``,
    ``contact``, ``control_hold``) in one tuple or list literal; every other module takes
    them from there (``SETTING_KEYS``, ``MODEL_KEYS``, ``Config.to_dict``)."""
    keys = {"dt", "t_max", "contact", "control_hold"}
    where = []
    for name, path in _module_files().items():
        if name.startswith("strider_jax.reference"):
            continue  # the independent model names its own settings
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Tuple | ast.List | ast.Set):
                strings = {e.value for e in node.elts if isinstance(e, ast.Constant)}
                if keys <= strings:
                    where.append(name)
    assert where == ["strider_jax.core.config"]
