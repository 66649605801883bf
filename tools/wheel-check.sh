#!/usr/bin/env bash
# Checks the one wheel tools/build-wheel.sh made (issue 23): abi3audit (only the stable ABI of its
# tag's CPython is used), auditwheel show (its manylinux tag holds: no library outside the policy),
# the stubs and py.typed inside; then installs it into a fresh venv of each CPython given, with no
# Rust toolchain on PATH, and runs the package's pytest suite in the last (newest) one and its
# interpreter-dependent part in the others (against the vidm binary cargo built, as before).
#
#   tools/wheel-check.sh WHEEL PYTHON...     e.g. ~/.pyenv/versions/3.9.18/bin/python3
#
# RAY_PYTHON=X.Y: the venv of CPython X.Y also gets Ray Data (pinned below) and runs the Ray route's
# test with VIDM_REQUIRE_RAY=1 (it fails rather than skips without Ray); the other venvs skip it.
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
WHEEL=$(realpath "$1"); shift
[ $# -ge 1 ] || { echo "usage: $0 WHEEL PYTHON..." >&2; exit 2; }
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
STARTED=$SECONDS
log() { printf 'wheel-check [%3ds]: %s\n' $((SECONDS - STARTED)) "$*"; }
fail() { log "FAILED: $*"; exit 1; }

python3 -m venv "$WORK/audit"
"$WORK/audit/bin/pip" install -q abi3audit==0.0.26 auditwheel==6.8.2
"$WORK/audit/bin/abi3audit" --strict --report "$WHEEL" > "$WORK/abi3audit.json" || { cat "$WORK/abi3audit.json"; fail "abi3audit"; }
"$WORK/audit/bin/auditwheel" show "$WHEEL" | tee "$WORK/auditwheel.txt"
tag=$(basename "$WHEEL" .whl | cut -d- -f5)
grep -q "consistent with the following platform tag: \"$tag\"" <(tr -s ' \n' ' ' < "$WORK/auditwheel.txt") \
  || fail "auditwheel does not confirm the wheel's tag $tag"
unzip -Z1 "$WHEEL" > "$WORK/files"
for f in vidm/__init__.pyi vidm/py.typed vidm/_vidm.abi3.so; do
  grep -qx "$f" "$WORK/files" || fail "the wheel has no $f"
done
log "$(basename "$WHEEL"): $(du -h "$WHEEL" | cut -f1), abi3audit and auditwheel ok, stubs and py.typed inside"

# No Rust: PATH without cargo's and rustup's folders (pip would need them to build from source).
NO_RUST_PATH=$(printf '%s' "$PATH" | tr ':' '\n' | grep -v -e '/\.cargo' -e '/\.rustup' | paste -sd: -)
RAY_VERSION=2.61.0
last=${!#}
for python in "$@"; do
  version=$("$python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
  # The wheel is one abi3 binary, the same library under every CPython: the last (newest) given runs
  # the whole suite; the others what depends on the interpreter (import through the stable ABI, the
  # stubs, errors, threads and the GIL, signals, logging, the README's snippet, adapter info),
  # without the byte-parity tests.
  select=(bindings/python/tests)
  [ "$python" = "$last" ] || select=(-m "not parity" bindings/python/tests/test_{info,errors,stubs,threads,interrupt,notes,readme}.py)
  venv="$WORK/py$version"
  "$python" -m venv "$venv"
  PATH="$NO_RUST_PATH" "$venv/bin/pip" install -q --only-binary vidm "$WHEEL" pytest pillow mypy
  require_ray=0
  if [ "$version" = "${RAY_PYTHON:-}" ]; then
    PATH="$NO_RUST_PATH" "$venv/bin/pip" install -q "ray[data]==$RAY_VERSION"
    require_ray=1
  fi
  PATH="$NO_RUST_PATH" "$venv/bin/python" -c 'import shutil, sys; sys.exit(shutil.which("cargo") is not None)' \
    || fail "cargo is on PATH"
  log "CPython $version: installed, running pytest"
  (cd "$REPO" && PATH="$NO_RUST_PATH" VIDM_REQUIRE_RAY=$require_ray "$venv/bin/python" -m pytest -q -p no:cacheprovider "${select[@]}") \
    || fail "pytest under CPython $version"
done
log "pytest passed under every CPython given"
