#!/usr/bin/env bash
# The FMU's Windows binary (binaries/win64/moldosc_plant.dll), cross-built on Debian 12.
#
# Why this way: rustup cannot download the x86_64-pc-windows-gnu standard library here (only the
# package registries are reachable), and Debian's prebuilt one (libstd-rust-dev-windows) is 1.63,
# older than the workspace's rust-version 1.85, while a std must come from its own compiler.
# Debian's rustc-web (1.96, bookworm-security) ships the std's source (rust-web-src) at
# $(rustc --print sysroot)/lib/rustlib/src/rust, which is where cargo's -Z build-std looks: the
# Windows std is compiled from that source by the compiler that uses it (RUSTC_BOOTSTRAP=1 lets a
# stable compiler take -Z). The std's own crates come from crates.io at the versions its
# library/Cargo.lock pins. MinGW-w64's gcc links.
#
# Usage: scripts/build-fmu-win64.sh   (env: JOBS, default 2). Prints the DLL's path.
set -euo pipefail
cd "$(dirname "$0")/.."
TRIPLE=x86_64-pc-windows-gnu
PACKAGES=(rustc-web cargo-web rust-web-src gcc-mingw-w64-x86-64 binutils-mingw-w64-x86-64)
missing=()
for p in "${PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "moldosc setup: installing ${missing[*]} (Debian) for the FMU's Windows binary" >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends -qq "${missing[@]}" >/dev/null
fi
# Debian's compiler and cargo, not rustup's (whose std for this target does not exist here).
rustc=/usr/bin/rustc
[ -f "$("$rustc" --print sysroot)/lib/rustlib/src/rust/library/std/Cargo.toml" ] || {
    echo "moldosc setup: no std source under $("$rustc" --print sysroot)/lib/rustlib/src/rust (rust-web-src)" >&2
    exit 1
}
PATH=/usr/bin:$PATH RUSTC=$rustc RUSTC_BOOTSTRAP=1 \
    CARGO_TARGET_X86_64_PC_WINDOWS_GNU_LINKER=x86_64-w64-mingw32-gcc \
    /usr/bin/cargo build --release --quiet -j"${JOBS:-2}" -p moldosc-fmu --target "$TRIPLE" \
    --target-dir target/win64 -Z build-std=std,panic_abort
# The symbols of the std built from source are most of its size; an importer needs only the exports.
x86_64-w64-mingw32-strip -o target/win64/moldosc_plant.dll "target/win64/$TRIPLE/release/moldosc_plant.dll"
echo "target/win64/moldosc_plant.dll"
