#!/usr/bin/env bash
# The installed C library as outside projects find it (issue 23): tools/install-c.sh into a temporary
# prefix, then the C++ example built as its own CMake project (find_package(vidm) -> vidm::vidm,
# CMAKE_PREFIX_PATH the prefix) and bindings/c/README.md's quickstart built with
# `pkg-config --cflags --libs vidm` alone; both run from an empty folder, with nothing from the
# source tree on their paths, and their output is checked. The programs must load the library by
# its SONAME (libvidm_c.so.N) from the prefix.
#
# Usage: tools/c-install-check.sh     (the temporary folder is removed on exit)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
STARTED=$SECONDS
log() { printf 'c-install-check [%3ds]: %s\n' $((SECONDS - STARTED)) "$*"; }
fail() { log "FAILED: $*"; exit 1; }

PREFIX="$WORK/prefix"
"$REPO/tools/install-c.sh" "$PREFIX" | tee "$WORK/installed"
soname=$(readelf -d "$PREFIX"/lib/libvidm_c.so | sed -n 's/.*(SONAME).*\[\(.*\)\]/\1/p')
[ -n "$soname" ] && [ "$soname" != libvidm_c.so ] || fail "the installed library has no versioned SONAME ($soname)"

cmake -S "$REPO/bindings/c/examples/cpp" -B "$WORK/cpp" -DCMAKE_PREFIX_PATH="$PREFIX" -DCMAKE_BUILD_TYPE=Release > "$WORK/cmake.log" \
  || { cat "$WORK/cmake.log"; fail "cmake could not configure the example against $PREFIX"; }
cmake --build "$WORK/cpp" > "$WORK/build.log" || { cat "$WORK/build.log"; fail "the C++ example did not build"; }
PKG_CONFIG_PATH="$PREFIX/lib/pkgconfig" pkg-config --exists --print-errors vidm
flags=$(PKG_CONFIG_PATH="$PREFIX/lib/pkgconfig" pkg-config --cflags --libs vidm)
cc -std=c11 -Wall -Wextra -Werror "$REPO/bindings/c/examples/c/quickstart.c" $flags -o "$WORK/quickstart"
log "built: cmake (vidm::vidm) and cc $flags"
for exe in "$WORK/cpp/factorize" "$WORK/quickstart"; do
  readelf -d "$exe" | grep -q "(NEEDED).*\[$soname\]" || fail "$exe does not load $soname"
done

mkdir "$WORK/run" && cd "$WORK/run"
# Mesa's compiled pipelines where the caller keeps them (a cold compile costs tens of seconds).
MESA_CACHE="${MESA_SHADER_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}}"
# CMake's imported target gives the executable a RUNPATH to the prefix; pkg-config gives no run
# path, so the quickstart finds the library through LD_LIBRARY_PATH (in a system prefix such as
# /usr/local, through ldconfig's cache instead).
env -i HOME="$WORK" PATH=/usr/bin:/bin WGPU_BACKEND="${WGPU_BACKEND:-vulkan}" MESA_SHADER_CACHE_DIR="$MESA_CACHE" "$WORK/cpp/factorize" > cpp.out \
  || { cat cpp.out; fail "the C++ example failed"; }
[ "$(grep -c '^frame ' cpp.out)" = 4 ] && [ "$(grep -c '^push ' cpp.out)" = 4 ] && grep -q '^vidm .*, ABI ' cpp.out \
  || { cat cpp.out; fail "the C++ example's output"; }
env -i HOME="$WORK" PATH=/usr/bin:/bin WGPU_BACKEND="${WGPU_BACKEND:-vulkan}" MESA_SHADER_CACHE_DIR="$MESA_CACHE" LD_LIBRARY_PATH="$PREFIX/lib" "$WORK/quickstart" > c.out \
  || { cat c.out; fail "the quickstart failed"; }
grep -q '^env: 12288 bytes; agent top: at' c.out || { cat c.out; fail "the quickstart's output"; }
log "both ran: $(head -n 1 cpp.out); $(cat c.out)"
