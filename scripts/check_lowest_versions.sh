#!/usr/bin/env bash
# The lower bounds in pyproject.toml are a promise to anyone whose environment already holds older
# packages (pip keeps an installed version that satisfies the bound). This installs the project with
# every direct dependency at its lowest allowed version into a throw-away venv and runs the test suite
# there. Arguments go to pytest (e.g. `scripts/check_lowest_versions.sh tests/test_viz_rerun.py`).
set -euo pipefail
cd "$(dirname "$0")/.."
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/tool"
"$work/tool/bin/python" -m pip install --quiet uv
uv="$work/tool/bin/uv"
"$uv" venv --quiet --python "$(command -v python3)" "$work/env"
# uv resolves the direct dependencies (pyproject.toml, dev extra included) to their lowest versions
VIRTUAL_ENV="$work/env" "$uv" pip install --quiet --resolution lowest-direct -e ".[dev]"
echo "lowest direct versions:"
VIRTUAL_ENV="$work/env" "$uv" pip list --format freeze |
    grep -i -E '^(gtsam|numpy|scipy|opencv-python-headless|georinex|hatanaka|pymap3d|rerun-sdk|pydantic|typer|rich|matplotlib|platformdirs|tomli-w|pytest|pytest-xdist|hypothesis|evo|nbclient|nbformat|ipykernel|scikit-image|ruff)=='
# the editable install leaves the checkout's own .venv alone; the suite runs from this venv
PATH="$work/env/bin:$PATH" VIRTUAL_ENV="$work/env" pytest "$@"
