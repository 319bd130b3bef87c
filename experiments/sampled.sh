#!/usr/bin/env bash
# Sampled TD against the expected verdict on Baird and random-baird (k = 8, uniform,
# seed 1): the fraction of seeds that diverge over (α, β) (21 × 21, T = 20 000,
# η = 1e-3, 8 seeds a pixel) for minibatch recentering at B = 16, 64, 256, 2048, the
# exact mean at B = 16, and a running mean (κ = 0.01, 0.1) at B = 256.
# Usage: experiments/sampled.sh [OUT_DIR]   (default out/sampled; about 30 s a run on
# two cores). Copies the PNGs to figures/sampled/ and writes figures/sampled/table.md.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/sampled}
cargo build --release --quiet
bin=target/release/crossnorm
mkdir -p figures/sampled
grid=(--alpha=-1:2:21 --beta=-1:2:21 --iters 20000 --seeds 8)
runs=(
  "exact-b16|--recenter exact --batch 16"
  "batch-b16|--recenter batch --batch 16"
  "batch-b64|--recenter batch --batch 64"
  "batch-b256|--recenter batch --batch 256"
  "batch-b2048|--recenter batch --batch 2048"
  "running-k0.01-b256|--recenter running --momentum 0.01 --batch 256"
  "running-k0.1-b256|--recenter running --momentum 0.1 --batch 256"
)
table=figures/sampled/table.md
{
  echo "| problem | run | sampled diverging pixels | expected (same rule at T) | expected (asymptotic) | agree | only sampled | only expected |"
  echo "|---|---|---|---|---|---|---|---|"
} >"$table.tmp"
for problem in baird mdps/random-baird-k8-uniform-s1.json; do
  tag=$(basename "$problem" .json)
  for r in "${runs[@]}"; do
    name=${r%%|*}; flags=${r#*|}
    # shellcheck disable=SC2086
    $bin sampled --problem "$problem" "${grid[@]}" $flags --out "$out/$tag-$name" >/dev/null
    cp "$out/$tag-$name/divergence.png" "figures/sampled/$tag-$name.png"
    python3 - "$out/$tag-$name/summary.json" "$tag" "$name" >>"$table.tmp" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | {sys.argv[3]} | {s['sampled_diverging_pixels']} | {s['expected_exceeding_pixels']} | "
      f"{s['expected_diverging_pixels']} | {s['agree']} | {s['sampled_diverges_expected_not']} | {s['expected_diverges_sampled_not']} |")
PY
  done
done
mv "$table.tmp" "$table"
echo "figures/sampled/*.png and $table updated from $out"
