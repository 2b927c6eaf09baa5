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
"$work/env/bin/python" - <<'PY'
import re
import tomllib
from importlib.metadata import version

project = tomllib.load(open("pyproject.toml", "rb"))["project"]
for requirement in project["dependencies"] + project["optional-dependencies"]["dev"]:
    name = re.match(r"[A-Za-z0-9_.-]+", requirement).group(0)
    print(f"  {name}=={version(name)}")
PY
# the editable install leaves the checkout's own .venv alone; the suite runs from this venv
PATH="$work/env/bin:$PATH" VIRTUAL_ENV="$work/env" pytest "$@"
