#!/usr/bin/env bash
# The GPU check of issue 4, in one call that ends within 8 minutes: build, the test suite on the GPU
# adapter, the schedule tuner (`vidm bench --tune`), `vidm bench` (full mode), the PyTorch baseline
# on CUDA, and the two side by side. Every
# step's output goes to one results file, $OUT/gpu-check.txt ($OUT: the device tool's output folder;
# ./gpu-check-results when unset), with the bench JSONs beside it.
#
#   tools/gpu-check.sh          run the check (on the machine with the GPU)
#   tools/gpu-check.sh --pack   on a machine with cargo: put the stripped binaries (vidm, the kernel,
#                               fixture (f32 and f16), full-size, shader and CLI tests) and the Vulkan
#                               loader package into .gpu-check/ (~13 MB, gzipped; list it in .git/info/exclude
#                               and carry it) for a GPU machine without a Rust toolchain
set -uo pipefail
cd "$(dirname "$0")/.."
root=$PWD
pack=.gpu-check

if [[ ${1:-} == --pack ]]; then
  set -e
  rm -rf "$pack" && mkdir -p "$pack/gl"
  cargo build --release
  cp target/release/vidm "$pack/"
  # Test executables have the fixtures' path (CARGO_MANIFEST_DIR) baked in: see manifest_dir below.
  cargo test --release --no-run --message-format=json 2>/dev/null | python3 -c '
import json, shutil, sys
# The library unit tests (every kernel against its CPU reference) and the integration tests.
wanted = {"integration"}
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") != "compiler-artifact" or not m.get("executable") or not m["profile"]["test"]:
        continue
    name = "lib" if "lib" in m["target"]["kind"] else m["target"]["name"]
    if name == "lib" or name in wanted:
        shutil.copy(m["executable"], sys.argv[1] + "/test-" + name)
' "$pack"
  strip "$pack"/vidm "$pack"/test-*
  # Compressed: the device tool carries at most 64 MiB, the checkout included.
  gzip -9 "$pack"/vidm "$pack"/test-*
  echo "$root" > "$pack/manifest_dir"
  (cd "$pack/gl" && apt-get download libvulkan1 >/dev/null)
  du -sh "$pack"
  exit 0
fi

out=${OUT:-$root/gpu-check-results}
mkdir -p "$out"
results=$out/gpu-check.txt
: > "$results"
deadline=$(( $(date +%s) + ${GPU_CHECK_SECONDS:-465} ))  # 8 minutes less a margin

log() { echo "$*" | tee -a "$results"; }

# step NAME CAP CMD...: CMD's output into the results file; killed after CAP s or at the deadline.
step() {
  local name=$1 cap=$2; shift 2
  local left=$(( deadline - $(date +%s) ))
  (( cap > left )) && cap=$left
  if (( cap < 15 )); then log "== $name: skipped, no time left"; return 1; fi
  log "== $name (time box ${cap} s): $*"
  local t0 rc
  t0=$(date +%s)
  timeout -k 5 "$cap" "$@" >> "$results" 2>&1
  rc=$?
  log "== $name: exit $rc after $(( $(date +%s) - t0 )) s$( (( rc == 124 || rc == 137 )) && echo ', timed out')"
  return $rc
}

log "gpu-check $(date -u +%FT%TZ) on $(hostname), commit $(git rev-parse --short HEAD 2>/dev/null)$(git diff --quiet 2>/dev/null || echo ' (with local changes)')"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader >> "$results" 2>&1 || log "no nvidia-smi"
log "$(nproc) CPUs, load $(cut -d' ' -f1-3 /proc/loadavg)"

# Vulkan: the loader from the packed packages when the machine has none; NVIDIA's ICD where it lives.
if ! ldconfig -p | grep -q libvulkan.so.1 && compgen -G "$pack/gl/*.deb" > /dev/null; then
  for f in "$pack"/gl/*.deb; do dpkg -x "$f" /; done
  ldconfig
fi
nvidia_icd=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
if [[ -z ${VK_DRIVER_FILES:-} && -f $nvidia_icd ]] && ! ls /usr/share/vulkan/icd.d/nvidia* /etc/vulkan/icd.d/nvidia* > /dev/null 2>&1; then
  export VK_DRIVER_FILES=$nvidia_icd
fi
export WGPU_BACKEND=${WGPU_BACKEND:-vulkan} PYTHONUNBUFFERED=1

if command -v cargo > /dev/null; then
  vidm=target/release/vidm
  step build 240 cargo test --release --no-run
  step tests 120 cargo test --release
elif [[ -f $pack/vidm.gz ]]; then
  for f in "$pack"/*.gz; do gunzip -c "$f" > "${f%.gz}" && chmod +x "${f%.gz}"; done
  vidm=$pack/vidm
  log "no cargo: using the binaries packed in $pack"
  manifest=$(cat "$pack/manifest_dir")
  # The tests find their fixtures (and the CLI tests the binary) under the packing machine's path.
  if [[ ! -e $manifest ]]; then mkdir -p "$(dirname "$manifest")" && ln -s "$root" "$manifest"; fi
  mkdir -p "$manifest/target/release" && cp -n "$pack/vidm" "$manifest/target/release/vidm" 2>/dev/null
  # The tests' large fixtures: build.rs unpacks them where cargo builds; here, beside their .gz.
  for gz in tests/fixtures/vidm-tiny/*.gz; do [[ -f ${gz%.gz} ]] || gunzip -k "$gz"; done
  [[ -x $pack/test-lib ]] && step "tests lib" 60 "$pack/test-lib"
  [[ -x $pack/test-integration ]] && step "tests integration" 120 "$pack/test-integration" fixture_tiny:: fixture_f16:: full_size:: shaders:: vidm_cli::
else
  vidm=
  log "no cargo and no $pack: nothing to build or test (see --pack)"
fi

if [[ -n $vidm && -x $vidm ]]; then
  # The tuner first: every schedule candidate timed at the U-Nets' shapes on this card (unbounded,
  # cached), so the bench below runs the card's own choices; `vidm info` lists them.
  step tune 120 "$vidm" bench --tune --unet --config tiny,medium,full,ldm-full --runs 1 --budget-s 2
  "$vidm" info >> "$results" 2>&1
  step bench 180 "$vidm" bench --budget-s 5 --json "$out/vidm-bench.json"
  # The card's own ceilings (the register-only FMA and vec4 copy rows) and the best GEMM against them.
  [[ -f $out/vidm-bench.json ]] && python3 - "$out/vidm-bench.json" <<'PY' | tee -a "$results"
import json, sys
r = json.load(open(sys.argv[1]))
print(f"adapter peaks: arithmetic {r['arith_peak_gflops']:.1f} GFLOP/s, streaming {r['stream_peak_gbps']:.1f} GB/s; "
      f"best GEMM {r['best_gemm_gflops']:.1f} GFLOP/s ({r['best_gemm_gflops'] / r['arith_peak_gflops']:.2f} of the arithmetic peak), "
      f"best concat {r['best_stream_gbps']:.1f} GB/s ({r['best_stream_gbps'] / r['stream_peak_gbps']:.2f} of the streaming peak)")
PY
  step bench-f16 60 "$vidm" bench --unet --precision f16 --budget-s 5 --json "$out/vidm-bench-f16.json"
fi

if python3 -c 'import torch, sys; sys.exit(not torch.cuda.is_available())' 2> /dev/null; then
  cases=$out/vidm-bench.json
  [[ -f $cases ]] || { cases=$out/vidm-cases.json; [[ -n $vidm ]] && "$vidm" bench --list --json "$cases"; }
  step torch-cuda 120 python3 tools/torch_baseline.py --device cuda --budget-s 3 --cases "$cases" --json "$out/torch-cuda.json"
else
  log "torch with CUDA is not available: no PyTorch baseline"
fi

if [[ -f $out/vidm-bench.json && -f $out/torch-cuda.json ]]; then
  log "== side by side (A = vidm, B = torch CUDA)"
  python3 tools/compare_bench.py "$out/vidm-bench.json" "$out/torch-cuda.json" >> "$results" 2>&1
fi
log "== done $(date -u +%FT%TZ), load $(cut -d' ' -f1-3 /proc/loadavg)"
