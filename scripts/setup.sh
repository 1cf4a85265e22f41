#!/usr/bin/env bash
# Set up the development environment: .venv with pinned dependencies and the
# Rust extension built in release mode. Safe to run again; fast when nothing
# changed.
set -euo pipefail
cd "$(dirname "$0")/.."
FMU_TRIPLE=x86_64-unknown-linux-gnu
FMU_GLIBC=2.17
if ! command -v cargo >/dev/null 2>&1; then
    echo "moldosc setup: cargo (Rust) is required: https://rustup.rs" >&2
    exit 1
fi
if [ ! -x .venv/bin/python ]; then
    python3 -m venv .venv
fi
stamp=.venv/.requirements.lock.sha256
want=$(sha256sum requirements.lock | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -r requirements.lock
    echo "$want" > "$stamp"
fi
VIRTUAL_ENV="$PWD/.venv" PATH="$PWD/.venv/bin:$PATH" \
    .venv/bin/maturin develop --release --quiet 2>&1 | grep -v -E "^(📦|✏️|🛠|🔗|🐍)|Requirement already satisfied" || true
.venv/bin/python -c "import moldosc" || { echo "moldosc setup: the extension did not build" >&2; exit 1; }
# The FMU's shared library (moldosc fmu export packs it), linked by zig against glibc 2.17 (the manylinux2014
# baseline: RHEL 7 and everything since), so that an importer on an older distribution than this one loads it.
PATH="$PWD/.venv/bin:$PATH" cargo zigbuild --release --quiet -p moldosc-fmu --target "$FMU_TRIPLE.$FMU_GLIBC"
mkdir -p python/moldosc/fmu_binaries/linux64
cp -f "target/$FMU_TRIPLE/release/libmoldosc_plant.so" python/moldosc/fmu_binaries/linux64/moldosc_plant.so
# The Windows binary (x86_64-pc-windows-gnu, see the script for how it is built here).
dll=$(bash scripts/build-fmu-win64.sh)
mkdir -p python/moldosc/fmu_binaries/win64
cp -f "$dll" python/moldosc/fmu_binaries/win64/moldosc_plant.dll
