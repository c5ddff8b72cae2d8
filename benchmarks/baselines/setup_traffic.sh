#!/usr/bin/env bash
# The traffic baseline's own venv (benchmarks/.venv-traffic): never installed into the product's.
set -euo pipefail
cd "$(dirname "$0")/.."
py=python3.11; command -v $py >/dev/null || py=python3
[ -x .venv-traffic/bin/python ] || "$py" -m venv .venv-traffic
.venv-traffic/bin/python -m pip install -q --disable-pip-version-check -r baselines/requirements-traffic.txt
echo "setup_traffic: benchmarks/.venv-traffic ready" >&2
