#!/usr/bin/env bash
# Installs the C ABI as C and C++ projects expect, under PREFIX:
#   LIBDIR/libvidm_c.so.MAJOR.MINOR (SONAME libvidm_c.so.MAJOR) and the links libvidm_c.so.MAJOR,
#   libvidm_c.so; INCLUDEDIR/vidm.h; LIBDIR/pkgconfig/vidm.pc (pkg-config vidm);
#   LIBDIR/cmake/vidm/vidmConfig{,Version}.cmake (find_package(vidm) -> vidm::vidm).
# MAJOR and MINOR are the header's VIDM_ABI_MAJOR and VIDM_ABI_MINOR; the version is vidm-c's.
#
#   tools/install-c.sh PREFIX [--libdir DIR] [--includedir DIR]     (defaults PREFIX/lib, PREFIX/include)
#
# What cargo-c's `cargo cinstall` does, without building cargo-c (a long compile): the library is
# linked once more by `cargo rustc` with the SONAME (only vidm-c is rebuilt; the engine's crates
# are reused from the target folder), and the pkg-config and CMake files are written from
# bindings/c/vidm.pc.in and bindings/c/cmake/*.in. The CMake files locate the library relative to
# themselves, so the installed tree may be moved; vidm.pc names PREFIX.
set -euo pipefail
cd "$(dirname "$0")/.."

usage() { echo "usage: $0 PREFIX [--libdir DIR] [--includedir DIR]" >&2; exit 2; }
[ $# -ge 1 ] || usage
prefix="$(realpath -m "$1")"; shift
libdir="$prefix/lib"; includedir="$prefix/include"
while [ $# -gt 0 ]; do
  case "$1" in
    --libdir) [ $# -ge 2 ] || usage; libdir="$(realpath -m "$2")"; shift 2 ;;
    --includedir) [ $# -ge 2 ] || usage; includedir="$(realpath -m "$2")"; shift 2 ;;
    *) usage ;;
  esac
done

header=bindings/c/include/vidm.h
abi() { sed -n "s/^#define VIDM_ABI_$1 \([0-9][0-9]*\)\$/\1/p" "$header"; }
major="$(abi MAJOR)"; minor="$(abi MINOR)"
version="$(sed -n 's/^version = "\(.*\)"$/\1/p' bindings/c/Cargo.toml | head -n 1)"
[ -n "$major" ] && [ -n "$minor" ] && [ -n "$version" ] || { echo "$0: no VIDM_ABI_MAJOR/MINOR in $header or version in bindings/c/Cargo.toml" >&2; exit 1; }
soname="libvidm_c.so.$major"
file="libvidm_c.so.$major.$minor"

cargo rustc --release --locked -p vidm-c --lib --crate-type cdylib -- -C "link-arg=-Wl,-soname,$soname"
target="$(cargo metadata --format-version 1 --no-deps | sed 's/.*"target_directory":"\([^"]*\)".*/\1/')"
built="$target/release/libvidm_c.so"
readelf -d "$built" | grep -q "(SONAME).*\[$soname\]" || { echo "$0: $built has no SONAME $soname" >&2; exit 1; }

install -d "$libdir/pkgconfig" "$libdir/cmake/vidm" "$includedir"
install -m 755 "$built" "$libdir/$file"
ln -sfn "$file" "$libdir/$soname"
ln -sfn "$soname" "$libdir/libvidm_c.so"
install -m 644 "$header" "$includedir/vidm.h"

fill() { # template -> destination, with the install's values
  sed -e "s|@PREFIX@|$prefix|g" -e "s|@LIBDIR@|$libdir|g" -e "s|@INCLUDEDIR@|$includedir|g" \
    -e "s|@INCLUDEDIR_FROM_LIBDIR@|$(realpath -m --relative-to="$libdir" "$includedir")|g" \
    -e "s|@VERSION@|$version|g" -e "s|@VERSION_MAJOR@|${version%%.*}|g" \
    -e "s|@VERSION_MINOR@|$(echo "$version" | cut -d. -f2)|g" \
    -e "s|@LIBRARY_FILE@|$file|g" -e "s|@SONAME@|$soname|g" "$1" > "$2.partial"
  chmod 644 "$2.partial"
  mv "$2.partial" "$2"
}
fill bindings/c/vidm.pc.in "$libdir/pkgconfig/vidm.pc"
fill bindings/c/cmake/vidmConfig.cmake.in "$libdir/cmake/vidm/vidmConfig.cmake"
fill bindings/c/cmake/vidmConfigVersion.cmake.in "$libdir/cmake/vidm/vidmConfigVersion.cmake"

echo "installed vidm $version (ABI $major.$minor) under $prefix:"
find "$prefix" \( -type f -o -type l \) | sort | sed 's/^/  /'
