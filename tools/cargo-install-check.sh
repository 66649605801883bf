#!/usr/bin/env bash
# `cargo install --path .` gives a vidm that works alone (issue 23): installs it into a temporary
# prefix (--root; no CARGO_HOME involved, --locked to Cargo.lock, the workspace's target folder
# reused so nothing already built is compiled again), then, from an empty folder with an empty HOME
# and a PATH of only the prefix and the system, runs its bundled example and each command that needs
# no file from outside: info, demo, inpaint, factor, batch, eval, convert, bench --list. (segment
# and --segmenter need a DeepLabV3 state dict the user downloads; the binary bundles none.) Every
# run is traced (strace, file system calls): opening anything under the source tree or the target
# folder fails the check, so the binary reads only what it embeds, its cache and its arguments.
#
# Usage: tools/cargo-install-check.sh       (needs strace; the temporary folder is removed on exit)
set -euo pipefail
REPO=$(cd "$(dirname "$0")/.." && pwd)
TARGET=$(cargo metadata --format-version 1 --no-deps --manifest-path "$REPO/Cargo.toml" | sed 's/.*"target_directory":"\([^"]*\)".*/\1/')
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
STARTED=$SECONDS
log() { printf 'cargo-install-check [%3ds]: %s\n' $((SECONDS - STARTED)) "$*"; }
fail() { log "FAILED: $*"; exit 1; }
command -v strace >/dev/null || fail "strace is not installed (apt-get install strace)"

cargo install --quiet --locked --path "$REPO" --root "$WORK/prefix" --target-dir "$TARGET"
log "installed: $(ls "$WORK/prefix/bin")"
mkdir -p "$WORK/home" "$WORK/run"
cd "$WORK/run"

# Mesa's compiled pipelines where the caller keeps them (outside HOME: a cold compile of every
# kernel costs tens of seconds on lavapipe; the driver's cache is not vidm's).
MESA_CACHE="${MESA_SHADER_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}}"
# vidm ARGS...: the installed binary, alone, traced; its file accesses go to trace.N.
runs=0
vidm() {
  runs=$((runs + 1))
  env -i HOME="$WORK/home" PATH="$WORK/prefix/bin:/usr/bin:/bin" WGPU_BACKEND="${WGPU_BACKEND:-vulkan}" \
    XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}" MESA_SHADER_CACHE_DIR="$MESA_CACHE" \
    strace -f -qq -e trace=%file -o "$WORK/trace.$runs" vidm "$@" > "$WORK/out.$runs" 2>&1 \
    || { cat "$WORK/out.$runs"; fail "vidm $*"; }
  # Any access counts, a failed one too (a path tried is a path depended on).
  if grep -F -e "\"$REPO/" -e "\"$TARGET/" "$WORK/trace.$runs" > "$WORK/touched"; then
    head -n 5 "$WORK/touched"
    fail "vidm $* looked into the source tree or the target folder"
  fi
  log "vidm $* : ok"
}

vidm --version
vidm info
vidm inpaint --steps 3 --out inpaint          # the bundled example: unpacked into HOME's cache
test -s inpaint/grid.png || fail "inpaint wrote no grid.png"
example=$(echo "$WORK"/home/.cache/vidm/example-*)
[ -d "$example/inputs/raw" ] || fail "the bundled example was not unpacked under $WORK/home/.cache/vidm"
vidm demo --out demo --frames 6
test -s demo/points.csv || fail "demo wrote no points.csv"
vidm factor --frames "$example/inputs/raw" --masks "$example/inputs/masks" --out factor --inpainter temporal
printf '%s\t%s\tclip\n' "$example/inputs/raw" "$example/inputs/masks" > clips.txt
vidm batch --manifest clips.txt --out batch --inpainter temporal
cmp factor/points.csv batch/clip/points.csv || fail "batch and factor disagree on the same clip"
vidm eval --pred demo/env --gt demo/gt --masks demo/mask
vidm convert --config "$example/config.yaml" "$example/model.safetensors" model.safetensors
vidm info --weights model.safetensors
vidm bench --list
log "all $runs runs passed"
