#!/usr/bin/env bash
# Download the wheels that benchmarks/gpu_session.sh installs on the GPU machine (which has
# no package registry): MuJoCo and MJX for CPython 3.12 on x86-64 Linux, in .whl/ (ignored
# by git; carry it with the device call: carry=[".whl"]). Pinned to the versions this
# project's MJX code was tested with here (mujoco 4.0.1 with mujoco-mjx 3.17.0); mujoco 4
# is split into mujoco (Python), mujoco-core and mujoco-studio (binary). absl-py, etils,
# scipy, numpy and jax are already in the GPU image. Total 29 MiB (measured 2026-12-15; the
# device call carries at most 64 MiB).
#   bash benchmarks/fetch_wheels.sh [DIR]
set -eu
dir=${1:-.whl}
mkdir -p "$dir"
exclude="$(git rev-parse --git-common-dir 2>/dev/null || echo .git)/info/exclude"
grep -qxF '/.whl/' "$exclude" 2>/dev/null || echo '/.whl/' >> "$exclude" || true
python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 \
  --implementation cp --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 \
  --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 -d "$dir" \
  mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-mjx==3.17.0 \
  glfw pyopengl trimesh
ls -la "$dir"
du -sh "$dir"
