#!/usr/bin/env bash
# Sampled TD on a Walker2d-v5 critic's features (issue 38): the 20k-step TD3 critic of
# experiments/walker-buffer.sh, every one of its 20 000 buffer transitions kept as a
# sampled row (`features --samples`), minibatch TD(0) over a 5 × 5 (α, β) grid in
# [−1, 2]², T = 10 000, η = 1e-3, 4 seeds a pixel: the exact mean, each minibatch's own
# (CrossNorm, B = 256), a separate statistics batch of 2048 rows (TD3 CrossNorm 2048)
# and a running mean (κ = 0.01), each against the expected update of the whole buffer.
# Usage: experiments/sampled-walker.sh [RUN_DIR] [OUT_DIR]
#   RUN_DIR: a run of `experiments/walker-buffer.sh RUN_DIR 20000` (default
#   out/walker-20k, trained first if absent: a few minutes); OUT_DIR default
#   out/sampled-walker. About 40 min on two cores. Copies the PNGs to figures/sampled/
#   and writes figures/sampled/walker.md.
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-out/walker-20k}
out=${2:-out/sampled-walker}
cargo build --release --quiet --features python
bin=target/release/crossnorm
[ -f "$run/checkpoint.bin" ] || experiments/walker-buffer.sh "$run" 20000 0
$bin features --run "$run" --samples 20000 --out "$out/features" >/dev/null
mkdir -p figures/sampled
grid=(--alpha=-1:2:5 --beta=-1:2:5 --iters 10000 --seeds 4 --batch 256)
md=figures/sampled/walker.md
{
  echo "# Sampled TD on the Walker2d 20k-step critic (experiments/sampled-walker.sh)"
  echo
  echo "| run | command | sampled diverging pixels | expected (same rule at T) | expected (asymptotic) | agree | only sampled | only expected | seconds |"
  echo "|---|---|---|---|---|---|---|---|---|"
} >"$md.tmp"
for r in "exact|--recenter exact" "batch-b256|--recenter batch" \
         "stats-batch-2048|--recenter stats-batch:2048" "running-k0.01|--recenter running --momentum 0.01"; do
  name=${r%%|*}; flags=${r#*|}
  # shellcheck disable=SC2086
  $bin sampled --problem "$out/features/problem.json" "${grid[@]}" $flags --out "$out/$name" >/dev/null
  cp "$out/$name/divergence.png" "figures/sampled/walker20k-$name.png"
  python3 - "$out/$name/summary.json" "$name" "sampled --problem FEATURES/problem.json ${grid[*]} $flags" >>"$md.tmp" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(f"| {sys.argv[2]} | `{sys.argv[3]}` | {s['sampled_diverging_pixels']} | {s['expected_exceeding_pixels']} | "
      f"{s['expected_diverging_pixels']} | {s['agree']} | {s['sampled_diverges_expected_not']} | "
      f"{s['expected_diverges_sampled_not']} | {s['seconds']:.0f} |")
PY
done
mv "$md.tmp" "$md"
echo "figures/sampled/walker20k-*.png and $md updated from $out"
