#!/usr/bin/env bash
# Builds the Python package's one wheel from a clone (issue 23): vidm-0.1.0-cp39-abi3-manylinux_2_XX_x86_64.whl,
# for every CPython >= 3.9 (PyO3's abi3-py39: only the stable ABI), stubs and py.typed inside.
# maturin (pinned below, in a venv of its own under the target folder) builds it against this
# machine's glibc and checks it as auditwheel would, tagging it with the oldest manylinux policy
# whose symbol versions it fits (manylinux_2_35 on Debian bookworm's glibc 2.36 toolchain). Needs Rust,
# cmake, nasm, a C compiler (libjpeg-turbo is built from the source the turbojpeg crate bundles) and
# a python3 with venv.
#
#   tools/build-wheel.sh [OUT_DIR]     (default dist/; prints the wheel's path last)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
OUT=$(realpath -m "${1:-$REPO/dist}")
MATURIN_VERSION=1.16.0
TARGET=$(cargo metadata --format-version 1 --no-deps --manifest-path "$REPO/Cargo.toml" | sed 's/.*"target_directory":"\([^"]*\)".*/\1/')
TOOLS="$TARGET/wheel-tools"
if [ ! -x "$TOOLS/bin/maturin" ] || [ "$("$TOOLS/bin/maturin" --version)" != "maturin $MATURIN_VERSION" ]; then
  rm -rf "$TOOLS"
  python3 -m venv "$TOOLS"
  "$TOOLS/bin/pip" install -q "maturin==$MATURIN_VERSION"
fi
mkdir -p "$OUT"
rm -f "$OUT"/vidm-*.whl
# The workspace's target folder: the engine's crates are shared with cargo's other builds.
CARGO_TARGET_DIR="$TARGET" "$TOOLS/bin/maturin" build --release --locked -m "$REPO/bindings/python/Cargo.toml" --out "$OUT" >&2
ls "$OUT"/vidm-*-cp39-abi3-*.whl
