#!/usr/bin/env bash
# The GPU check of issue 10 ("Scale"): `reefscout bench` on cpu and gpu, then one unit of the
# paper's full protocol (experiments/paper.toml: the sparse reef, gorgonia, initial image 0,
# every policy, d = 768) with --backend gpu and with --backend cpu, timed, with both times
# printed and the two results.csv compared byte for byte (decisions are exact on every
# backend). Run it where a GPU is at hand; CI never needs one.
#
#   tools/gpu_check.sh [TRIALS]      # default 100, the protocol's; e.g. 2 for a smoke run
#
# REEFSCOUT (default: target/release/reefscout, else reefscout on PATH) names the binary,
# GPU_CHECK_OUT (default: a temporary folder) where outputs go, GPU_CHECK_SHAPES the bench
# shapes (default: all); GPU_CHECK_DIM and GPU_CHECK_GRID (default 768 and 30, the
# protocol's) shrink the unit for a smoke run. Without a GPU, `--backend gpu` runs on
# lavapipe.
set -euo pipefail

trials="${1:-${GPU_CHECK_TRIALS:-100}}"
case "$trials" in
  '' | *[!0-9]* | 0) echo "gpu_check.sh: TRIALS must be a whole number ≥ 1, got '$trials'" >&2; exit 2 ;;
esac
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
bin="${REEFSCOUT:-}"
if [[ -z "$bin" ]]; then
  if [[ -x "$root/target/release/reefscout" ]]; then bin="$root/target/release/reefscout"; else bin="$(command -v reefscout || true)"; fi
fi
[[ -x "$bin" ]] || { echo "gpu_check.sh: no reefscout binary (build with cargo build --release or set REEFSCOUT)" >&2; exit 2; }
dim="${GPU_CHECK_DIM:-768}"
grid="${GPU_CHECK_GRID:-30}"
out="${GPU_CHECK_OUT:-$(mktemp -d)}"
mkdir -p "$out"

echo "== machine"
echo "load: $(cut -d' ' -f1-3 /proc/loadavg); cpus: $(nproc)"
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true

echo "== bench (cpu, gpu)"
shapes=()
[[ -n "${GPU_CHECK_SHAPES:-}" ]] && shapes=(--shapes "$GPU_CHECK_SHAPES")
"$bin" bench --backends cpu,gpu "${shapes[@]}" --json "$out/bench.json"

# One unit of the full protocol: the paper's file narrowed to one site, species and image.
exp="$out/unit.toml"
cat > "$exp" <<TOML
name = "paper-unit"
seed = 0
trials = $trials
policies = "all"
initial_images = 1

[[site]]
name = "sparse"
synthetic = "sparse"
dim = $dim
grid = $grid
species = ["gorgonia"]
TOML

declare -A secs
for backend in gpu cpu; do
  echo "== one unit of the full protocol, $trials trials, --backend $backend"
  rm -rf "$out/$backend"
  start=$(date +%s.%N)
  "$bin" evaluate "$exp" --out "$out/$backend" --backend "$backend"
  end=$(date +%s.%N)
  secs[$backend]=$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.3f", b - a }')
done

echo "== result"
awk -v t="$trials" -v g="${secs[gpu]}" -v c="${secs[cpu]}" \
  -v d="$dim" -v n="$grid" \
  'BEGIN { printf "unit (sparse %sx%s gorgonia, %s trials, d=%s): gpu %.1f s, cpu %.1f s, gpu/cpu %.2f\n", n, n, t, d, g, c, g / c }'
if cmp -s "$out/gpu/results.csv" "$out/cpu/results.csv"; then
  echo "results.csv: byte-identical on gpu and cpu"
else
  echo "results.csv differs between gpu and cpu" >&2
  exit 1
fi
echo "outputs in $out"
