#!/usr/bin/env bash
# Every test: the Rust core's unit and integration tests, then pytest.
# Pass `--slow` to include the tests marked slow as well.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
marker=(-m "not slow")
if [ "${1:-}" = "--slow" ]; then
    marker=()
    shift
fi
cargo test --release --quiet -p moldosc-core -p moldosc-rt -p moldosc-fmu
.venv/bin/python -m pytest -q "${marker[@]}" "$@"
