"""Import boundaries of the package (``docs/architecture.md``).

Each check runs in a fresh interpreter (``sys.modules`` of the test process already holds
JAX): the independent reference and the plots and CLI layers load no JAX, ``strider
--help`` loads neither JAX nor pandas, and the metrics and tables do not import the
integrator.
"""

from __future__ import annotations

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


def _modules(subpackage: str) -> list[str]:
    """The subpackage and its modules (``__main__`` runs the program when imported)."""
    path = PACKAGE / subpackage
    return [f"strider_jax.{subpackage}"] + sorted(
        f"strider_jax.{subpackage}.{m.name}" for m in pkgutil.iter_modules([str(path)])
        if m.name != "__main__")


def test_bare_package_import_loads_no_jax():
    loaded = _loaded_after("import strider_jax; assert strider_jax.__version__")
    assert "jax" not in loaded and "strider_jax.simulate" not in loaded


def test_lazy_names_resolve():
    loaded = _loaded_after(
        "import strider_jax\n"
        "from strider_jax import simulate, Solution, METRIC_NAMES, load\n"
        "import strider_jax.simulate\n"
        "assert callable(simulate) and strider_jax.simulate is simulate\n"
        "assert set(strider_jax.__all__) - {'__version__'} <= set(dir(strider_jax))\n"
        "assert len(METRIC_NAMES) > 20 and Solution.__module__ == 'strider_jax.types'")
    assert "jax" in loaded


def test_reference_loads_no_jax():
    loaded = _loaded_after(
        "import strider_jax.reference as r\n"
        "q0 = r.initial_pose(r.resolve_params({}))\n"
        "assert q0 is not None and q0.shape == (4,)")
    assert "jax" not in loaded
    assert not {m for m in loaded if m.startswith("strider_jax.")} - {
        m for m in loaded if m.startswith("strider_jax.reference")}


# modules that still import JAX at import time (listed one by one, so that each one the
# plots / CLI boundary work frees turns its xfail into a strict failure to flip): JAX
# through design.py / config.py, which import it at module level, and plots/step.py's
# own vmap (plots/refine.py imports none, but plots/__init__ imports plots/step.py)
_BOUNDARY = "owned by the plots/cli boundary work"
_JAX_AT_IMPORT = {
    module: _BOUNDARY for module in [
        "strider_jax.plots",
        "strider_jax.plots._common",
        "strider_jax.plots.compare",
        "strider_jax.plots.contact",
        "strider_jax.plots.heatmap",
        "strider_jax.plots.oat",
        "strider_jax.plots.pairs",
        "strider_jax.plots.refine",
        "strider_jax.plots.sensitivity",
        "strider_jax.plots.step",
    ]
}


def _boundary_params(subpackage: str) -> list:
    return [pytest.param(m, marks=pytest.mark.xfail(strict=True, reason=_JAX_AT_IMPORT[m]))
            if m in _JAX_AT_IMPORT else m for m in _modules(subpackage)]


@pytest.mark.parametrize("module", _boundary_params("plots") + _boundary_params("cli"))
def test_plots_and_cli_import_no_jax(module):
    assert "jax" not in _loaded_after(f"import {module}")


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


@pytest.mark.parametrize("module", ["strider_jax.metrics", "strider_jax.table"])
def test_metrics_and_tables_do_not_import_the_integrator(module):
    loaded = _loaded_after(f"import {module}")
    assert "strider_jax.integrate" not in loaded and "strider_jax.modes" not in loaded
