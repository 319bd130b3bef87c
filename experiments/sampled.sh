#!/usr/bin/env bash
# Sampled TD against the expected verdict on Baird and random-baird (k = 8, uniform,
# seed 1): the fraction of seeds that diverge over (α, β) (21 × 21, T = 20 000,
# η = 1e-3, 8 seeds a pixel) for minibatch recentering at B = 16, 64, 256, 2048, the
# exact mean at B = 16, a running mean (κ = 0.01, 0.1) at B = 256, the same with the
# joint-std scale (batch at B = 16, CrossRenorm's clipped renorm at κ = 0.01), full
# transitions with ρ = π/μ (Baird, 11 × 11, 4 seeds), and maps over (B, η) and (B, κ)
# at CrossNorm's (½, ½) and CrossRenorm's (0.99, 0.01) on random-baird.
# Usage: experiments/sampled.sh [OUT_DIR]   (default out/sampled; about 15 min on two
# cores). Copies the PNGs to figures/sampled/ and writes figures/sampled/table.md.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/sampled}
cargo build --release --quiet --features python
bin=target/release/crossnorm
mkdir -p figures/sampled
grid=(--alpha=-1:2:21 --beta=-1:2:21 --iters 20000 --seeds 8)
small=(--alpha=-1:2:11 --beta=-1:2:11 --iters 20000 --seeds 4)
runs=(
  "exact-b16|${grid[*]} --recenter exact --batch 16"
  "batch-b16|${grid[*]} --recenter batch --batch 16"
  "batch-b64|${grid[*]} --recenter batch --batch 64"
  "batch-b256|${grid[*]} --recenter batch --batch 256"
  "batch-b2048|${grid[*]} --recenter batch --batch 2048"
  "running-k0.01-b256|${grid[*]} --recenter running --momentum 0.01 --batch 256"
  "running-k0.1-b256|${grid[*]} --recenter running --momentum 0.1 --batch 256"
  "exact-jointstd-b16|${grid[*]} --recenter exact --batch 16 --scale joint-std"
  "batch-jointstd-b16|${grid[*]} --recenter batch --batch 16 --scale joint-std"
  "running-jointstd-k0.01-b256|${grid[*]} --recenter running --momentum 0.01 --batch 256 --scale joint-std"
)
baird_only=(
  "transitions-exact-b256|${small[*]} --recenter exact --batch 256 --transitions"
  "transitions-batch-b256|${small[*]} --recenter batch --batch 256 --transitions"
)
rb_only=(
  "batch-b-eta-crossnorm|--alpha 0.5 --beta 0.5 --batch log:2:512:9 --eta log:1e-3:1e-1:9 --iters 20000 --seeds 8 --recenter batch"
  "running-b-kappa-crossrenorm|--alpha 0.99 --beta 0.01 --batch log:2:512:9 --momentum log:1e-3:1:7 --eta 0.01 --iters 20000 --seeds 8 --recenter running"
)
table=figures/sampled/table.md
{
  echo "| problem | run | pixels | sampled diverging pixels | expected (same rule at T) | expected (asymptotic) | agree | only sampled | only expected | seconds |"
  echo "|---|---|---|---|---|---|---|---|---|---|"
} >"$table.tmp"
for problem in baird mdps/random-baird-k8-uniform-s1.json; do
  tag=$(basename "$problem" .json)
  list=("${runs[@]}")
  if [ "$tag" = baird ]; then list+=("${baird_only[@]}"); else list+=("${rb_only[@]}"); fi
  for r in "${list[@]}"; do
    name=${r%%|*}; flags=${r#*|}
    # shellcheck disable=SC2086
    $bin sampled --problem "$problem" $flags --out "$out/$tag-$name" >/dev/null
    cp "$out/$tag-$name/divergence.png" "figures/sampled/$tag-$name.png"
    python3 - "$out/$tag-$name/summary.json" "$tag" "$name" >>"$table.tmp" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
px = s["agree"] + s["sampled_diverges_expected_not"] + s["expected_diverges_sampled_not"]
print(f"| {sys.argv[2]} | {sys.argv[3]} | {px} | {s['sampled_diverging_pixels']} | {s['expected_exceeding_pixels']} | "
      f"{s['expected_diverging_pixels']} | {s['agree']} | {s['sampled_diverges_expected_not']} | "
      f"{s['expected_diverges_sampled_not']} | {s['seconds']:.1f} |")
PY
  done
done
mv "$table.tmp" "$table"
echo "figures/sampled/*.png and $table updated from $out"
