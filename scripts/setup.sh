#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install the
# project with its development extras. Needs only python3 (3.11 or newer).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    "$PY" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check --upgrade pip >/dev/null 2>&1 || true
.venv/bin/python -m pip install --quiet --disable-pip-version-check -e ".[dev,campaign]" 2>&1 \
    | grep -v -E "^WARNING: Location|^\s*$" || true
.venv/bin/python -c "import numpy, scipy, casadi, pythonfmu, fmpy" \
    || { echo "setup: the virtual environment is incomplete" >&2; exit 1; }
