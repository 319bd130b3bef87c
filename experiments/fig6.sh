#!/usr/bin/env bash
# CrossNorm paper, Figure 6 (a) and (c): ln V̄ of expected TD(0) after T = 50 000
# updates (η = 1e-3, γ = 0.99) over α, β ∈ [−1, 2] (201 × 201), for Baird's
# counterexample (a) and Baird's MDP with random features (c).
# Usage: experiments/fig6.sh [OUT_DIR]   (default out/fig6); copies the PNGs to figures/.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/fig6}
cargo build --release --quiet
bin=target/release/crossnorm
$bin phase-diagram --problem baird --out "$out/a-baird"
for f in random-baird-k8-uniform-s1 random-baird-k8-gaussian-s1 random-baird-k64-gaussian-s1; do
  $bin phase-diagram --problem "mdps/$f.json" --out "$out/c-$f"
done
cp "$out/a-baird/heatmap.png" figures/fig6a-baird.png
for f in random-baird-k8-uniform-s1 random-baird-k8-gaussian-s1 random-baird-k64-gaussian-s1; do
  cp "$out/c-$f/heatmap.png" "figures/fig6c-$f.png"
done
echo "figures/fig6a-baird.png and figures/fig6c-*.png updated from $out"
