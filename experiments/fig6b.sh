#!/usr/bin/env bash
# CrossNorm paper, Figure 6(b): ln V̄ of expected TD(0) (T = 50 000, η = 1e-3, γ = 0.99)
# over α, β ∈ [−1, 2] on the last-layer features (256 + bias = 257) of a TD3 critic
# trained on Walker2d, over its replay buffer, rewards 0, θ₀ = the critic's output layer.
# Usage: experiments/fig6b.sh [RUN_DIR] [GRID] [OUT_DIR] [VMAX]
#   defaults: out/walker-buffer-1M (the paper's 1M-step buffer, made with
#   experiments/walker-buffer.sh if absent: about 2 h on two cores), the paper's 101×101 grid
#   (1–2 min per diagram on two cores, features about 10 s), out/fig6b, and the default colour
#   scale; VMAX caps the trained diagram's colour bar (the committed figure: 1).
#   The 20k-step version: experiments/fig6b.sh out/walker-buffer-20k 101 out/fig6b-20k
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-out/walker-buffer-1M}; grid=${2:-101}; out=${3:-out/fig6b}; vmax=${4:-}
if [ ! -d "$run/buffer" ]; then
  case "$run" in
    *-20k) experiments/walker-buffer.sh "$run" 20000 ;;
    *-100k) experiments/walker-buffer.sh "$run" 100000 ;;
    *) experiments/walker-buffer.sh "$run" 1000000 ;;
  esac
fi
# Figures are named after the run: out/walker-buffer-1M → figures/fig6b-walker-*-1M.png.
tag=$(basename "$run"); tag=${tag#walker-buffer}
cargo build --release --quiet --features python
bin=target/release/crossnorm
$bin features --run "$run" --out "$out/features"
$bin phase-diagram --problem "$out/features/problem.json" --alpha "-1:2:$grid" --beta "-1:2:$grid" \
  ${vmax:+--vmax "$vmax"} --out "$out/trained"
cp "$out/trained/heatmap.png" "figures/fig6b-walker-trained$tag.png"
# The comparison: the same buffer through a freshly initialized critic of the same shape.
$bin features --run "$run" --untrained --out "$out/features-untrained"
$bin phase-diagram --problem "$out/features-untrained/problem.json" --alpha "-1:2:$grid" --beta "-1:2:$grid" --out "$out/untrained"
cp "$out/untrained/heatmap.png" "figures/fig6b-walker-untrained$tag.png"
echo "figures/fig6b-walker-trained$tag.png and figures/fig6b-walker-untrained$tag.png updated from $out"
