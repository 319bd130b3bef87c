#!/usr/bin/env bash
# CrossNorm paper, Figure 6(b): ln V̄ of expected TD(0) (T = 50 000, η = 1e-3, γ = 0.99)
# over α, β ∈ [−1, 2] on the last-layer features (256 + bias = 257) of a TD3 critic
# trained on Walker2d, over its replay buffer, rewards 0, θ₀ = the critic's output layer.
# Usage: experiments/fig6b.sh [RUN_DIR] [GRID] [OUT_DIR]
#   defaults: out/walker-buffer-20k and the paper's 101×101 grid (≈ 3 min per diagram here).
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-out/walker-buffer-20k}; grid=${2:-101}; out=${3:-out/fig6b}
[ -d "$run/buffer" ] || experiments/walker-buffer.sh "$run" 20000
cargo build --release --quiet --features python
bin=target/release/crossnorm
$bin features --run "$run" --out "$out/features"
$bin phase-diagram --problem "$out/features/problem.json" --alpha "-1:2:$grid" --beta "-1:2:$grid" --out "$out/trained"
cp "$out/trained/heatmap.png" figures/fig6b-walker-trained.png
# The comparison: the same buffer through a freshly initialized critic of the same shape.
$bin features --run "$run" --untrained --out "$out/features-untrained"
$bin phase-diagram --problem "$out/features-untrained/problem.json" --alpha "-1:2:$grid" --beta "-1:2:$grid" --out "$out/untrained"
cp "$out/untrained/heatmap.png" figures/fig6b-walker-untrained.png
echo "figures/fig6b-walker-trained.png and figures/fig6b-walker-untrained.png updated from $out"
