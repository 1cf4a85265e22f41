#!/usr/bin/env bash
# Main job: reproduce the Nucor lab testbed case and write its report.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/moldosc reproduce nucor-testbed --out reports/nucor-testbed "$@"
