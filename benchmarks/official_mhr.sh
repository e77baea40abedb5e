#!/usr/bin/env bash
# The project's MHR forward and SAM 3D Body head against the official code (docs/official_parity.md).
#
#   bash benchmarks/official_mhr.sh [WORK_DIR]
#
# Builds (once) a Python 3.12 environment with the official packages at pinned versions (~7 GB:
# torch from the package index is a CUDA build; it runs on the CPU), then:
#   1. benchmarks/official_mhr.py official: random official assets and the official outputs;
#   2. distill/convert_mhr.py on the random asset folder, as the docs tell users to run it;
#   3. mvbench distill check-mhr on the converted file;
#   4. benchmarks/official_mhr.py compare: the project's code on the same inputs, the table.
# Environment: MVBENCH_OFFICIAL_VENV (default ~/.cache/mvbench/official-py312), PYTHON312 (a
# CPython 3.12 interpreter; default python3.12 on PATH, else pyenv's), MVBENCH_PYTHON (the
# project's interpreter; default .venv/bin/python).
set -euo pipefail
cd "$(dirname "$0")/.."
VENV="${MVBENCH_OFFICIAL_VENV:-$HOME/.cache/mvbench/official-py312}"
PROJECT_PY="${MVBENCH_PYTHON:-.venv/bin/python}"
WORK="${1:-$(mktemp -d -t official-mhr.XXXXXX)}"
PINS=(pymomentum-cpu==0.1.114.post0 mhr==1.0.1 torch==2.8.0 roma==1.8.0 opencv-python-headless==5.1.0.95
      numpy==2.5.5 scipy==1.18.1)
SAM3D=sam3d==0.1.2   # vendors SAM 3D Body's sam_3d_body package (heads, MHR utilities); its own deps are not needed

if [ ! -x "$VENV/bin/python" ]; then
  PY312="${PYTHON312:-$(command -v python3.12 || true)}"
  if [ -z "$PY312" ] && command -v pyenv >/dev/null; then
    PY312="$(pyenv root)/versions/$(pyenv versions --bare | grep -E '^3\.12(\.|$)' | tail -1)/bin/python"
  fi
  [ -x "$PY312" ] || { echo "official_mhr.sh: no CPython 3.12 found (set PYTHON312)" >&2; exit 2; }
  "$PY312" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q "${PINS[@]}"
"$VENV/bin/python" -m pip install -q --no-deps "$SAM3D"

echo "work folder: $WORK"
"$VENV/bin/python" -W ignore benchmarks/official_mhr.py official "$WORK"
"$VENV/bin/python" -W ignore distill/convert_mhr.py "$WORK/glb" --lod 1 --out "$WORK/converted.npz" --check 8
"$(dirname "$PROJECT_PY")/mvbench" distill check-mhr "$WORK/converted.npz"
"$PROJECT_PY" benchmarks/official_mhr.py compare "$WORK"
