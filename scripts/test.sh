#!/usr/bin/env bash
# Every check: the static checks first (clippy, ruff, mypy, stubtest of the
# extension's stub; they fail fast), then the Rust core's unit and integration
# tests, then pytest. Pass `--slow` to include the tests marked slow as well.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
marker=(-m "not slow")
if [ "${1:-}" = "--slow" ]; then
    marker=()
    shift
fi
echo "== cargo clippy (all crates, all targets, warnings are errors)"
cargo clippy --release --quiet --workspace --all-targets -- -D warnings
echo "== ruff check python tests"
.venv/bin/ruff check --quiet python tests
echo "== mypy (package moldosc)"
.venv/bin/mypy
echo "== stubtest moldosc._core (python/moldosc/_core.pyi against the extension)"
stubtest=(.venv/bin/python -m mypy.stubtest moldosc._core --mypy-config-file pyproject.toml)
if [ -f python/moldosc/_core.stubtest-allowlist ]; then
    stubtest+=(--allowlist python/moldosc/_core.stubtest-allowlist)
fi
"${stubtest[@]}"
echo "== cargo test (moldosc-core, moldosc-rt, moldosc-fmu)"
cargo test --release --quiet -p moldosc-core -p moldosc-rt -p moldosc-fmu
# The web view's tests drive a real browser: Debian's Chromium, installed here where this user may (root with
# apt-get); elsewhere they are skipped with a message saying so.
if ! command -v chromium >/dev/null 2>&1 && [ -z "${MOLDOSC_CHROMIUM:-}" ] && [ "$(id -u)" = 0 ] \
        && command -v apt-get >/dev/null 2>&1; then
    echo "== apt-get install chromium (for tests/test_web_browser.py)"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1 \
        || { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq --no-install-recommends chromium >/dev/null 2>&1; } \
        || echo "   (could not install chromium: the browser tests will be skipped)"
fi
echo "== pytest"
.venv/bin/python -m pytest -q "${marker[@]}" "$@"
