"""The CUDA kernels' registers, spills and machine-code size, on a machine without a GPU.

numba-cuda compiles each kernel of :mod:`strider_jax.engines.kernel.gpu` to PTX with
NVVM and ``ptxas -v`` assembles it for a compute capability (default 9.0, H100/H200), so a
change to the kernels' code can be judged before a GPU session (the 2026-12-25 session
found here that NVVM inlines libdevice's ``sinf``/``cosf`` range reduction at every one
of the step's ``trig_near`` calls, 220 KiB of lift-off kernel; see
``benchmarks/kernel_gpu_variants.py`` for what that costs on a card: nothing measurable).

It needs, beside the project's environment (a virtual environment made with
``--system-site-packages`` keeps them apart from it)::

    pip install numba-cuda cuda-bindings nvidia-cuda-nvcc-cu12 nvidia-cuda-nvrtc-cu12
    python benchmarks/cuda_ptx_report.py [--cc 9.0] [--max-registers 168] \\
        [--out-of-line trig,trig_near]

NVVM and ``ptxas`` come from the ``nvidia-cuda-nvcc-cu12`` wheel (``CUDA_HOME`` is set to
it unless given). Without a GPU numba-cuda cannot ask a device for its compute capability
when it compiles a device function; this script answers ``--cc`` for it. The numbers are
this NVVM's: the GPU image's numba-cuda and NVVM may allocate differently (its lift-off
fp32 kernel: 183 registers, against 254 from NVVM 12.9 here).
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import types
from pathlib import Path

KERNELS = ("_liftoff_f32", "_liftoff_queue_f32", "_free_f32", "_liftoff_f64")


def _nvcc_home() -> Path:
    """The ``nvidia-cuda-nvcc-cu12`` wheel's folder (``nvvm/``, ``bin/ptxas``)."""
    import nvidia.cuda_nvcc

    return Path(next(iter(nvidia.cuda_nvcc.__path__)))


def _signature(name: str) -> str:
    """The signature the engine launches ``name`` with (C-contiguous arrays)."""
    t = "float32" if name.endswith("f32") else "float64"
    queue = ", int64[::1]" if "queue" in name else ""
    return f"({t}[:, ::1], {t}[:, ::1], {t}[::1], int64, int64, int64{queue})"


def _text_bytes(cubin: Path) -> int | None:
    """The machine code's size: the ``.text.*`` sections of the cubin (``readelf``)."""
    if shutil.which("readelf") is None:
        return None
    listing = subprocess.run(["readelf", "-SW", str(cubin)], capture_output=True,
                             text=True).stdout
    sizes = re.findall(r"\.text\.\S+\s+\S+\s+\S+\s+\S+\s+([0-9a-f]+)", listing)
    return sum(int(size, 16) for size in sizes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cc", default="9.0", help="compute capability, e.g. 9.0")
    ap.add_argument("--kernels", default=",".join(KERNELS))
    ap.add_argument("--max-registers", type=int, default=0, help="ptxas's cap (0: none)")
    ap.add_argument("--out-of-line", default="",
                    help="equations.py functions kept out of line (gpu.out_of_line)")
    args = ap.parse_args()
    cc = tuple(int(x) for x in args.cc.split("."))
    home = _nvcc_home()
    os.environ.setdefault("CUDA_HOME", str(home))
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

    from strider_jax.engines.kernel import gpu  # the numpy shim before numba.cuda

    dispatcher = importlib.import_module("numba.cuda.dispatcher")
    dispatcher.get_current_device = lambda: types.SimpleNamespace(compute_capability=cc)
    names = tuple(n for n in args.out_of_line.split(",") if n)
    ptxas = home / "bin" / "ptxas"
    cap = [f"-maxrregcount={args.max_registers}"] if args.max_registers else []
    print(f"{'kernel':22} {'registers':>9} {'spill st/ld B':>14} {'stack B':>8} "
          f"{'code B':>8}")
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.kernels.split(","):
            kernel = getattr(gpu, name)
            with gpu.out_of_line(names):
                ptx, _ = gpu.cuda.compile_ptx(kernel.py_func, _signature(name), cc=cc)
            source, cubin = Path(tmp, f"{name}.ptx"), Path(tmp, f"{name}.cubin")
            source.write_text(ptx)
            report = subprocess.run([str(ptxas), f"-arch=sm_{cc[0]}{cc[1]}", "-v",
                                     *cap, str(source), "-o", str(cubin)],
                                    capture_output=True, text=True, check=True).stderr
            entry = report[report.index(name):] if name in report else report
            regs = re.search(r"Used (\d+) registers", entry)
            spill = re.search(r"(\d+) bytes spill stores, (\d+) bytes spill loads", entry)
            stack = re.search(r"(\d+) bytes stack frame", entry)
            print(f"{name:22} {regs.group(1) if regs else '?':>9} "
                  f"{(spill.group(1) + '/' + spill.group(2)) if spill else '?':>14} "
                  f"{stack.group(1) if stack else '?':>8} {_text_bytes(cubin) or '?':>8}")


if __name__ == "__main__":
    main()
