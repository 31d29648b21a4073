#!/usr/bin/env bash
# Set everything up, build the FMUs and run the project's main job.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/python -m orchestration.build
.venv/bin/python -m orchestration.paper "$@"
