#!/usr/bin/env bash
# Why the Walker2d diagram differs from the paper's Fig. 6(b): the expected-TD(0)
# phase diagram (T = 50 000, η = 1e-3, γ = 0.99, rewards 0) of critics trained with
# other presets, each with three feature variants:
#   default     the last-layer features as `features` extracts them
#   joint-std   phase-diagram --scale joint-std (recentered features divided by the
#               joint batch's standard deviation, as the CrossNorm layer does)
#   layernorm   features --feature-norm layernorm (each row normalized across its
#               hidden components before anything else)
# For a CrossNorm/CrossRenorm critic the extracted f is the output of its last
# normalization layer (Linear → ReLU → CrossNorm, eval mode: running statistics and
# the affine), so its default features are already normalized once.
# Usage: experiments/fig6b-critics.sh [OUT_DIR] [GRID] ["PRESET:STEPS ..."]
#   defaults: out/fig6b-critics, an 11×11 grid (the committed figures; 101 for the
#   paper's grid), and the runs measured for docs/results.md:
#   "td3-fig4:20000 td3-crossrenorm:8000 ddpg-crossnorm:8000" (256-256 critic and actor,
#   so k = 257; on two loaded cores the 8k-step runs took about 25 min each).
# Runs are trained into OUT_DIR/runs/PRESET-STEPS if absent; figures are copied to
# figures/fig6b-critics/PRESET-STEPS-VARIANT.png.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/fig6b-critics}; grid=${2:-11}
runs=${3:-"td3-fig4:20000 td3-crossrenorm:8000 ddpg-crossnorm:8000"}
# SEED (default 0): the training seed; a seed other than 0 is part of each tag
# (PRESET-STEPS-sSEED), so its runs and figures sit beside seed 0's.
seed=${SEED:-0}
if ! [[ $seed =~ ^[0-9]+$ ]]; then
  echo "fig6b-critics.sh: SEED=$seed: expected a non-negative integer" >&2
  exit 2
fi
cargo build --release --quiet --features python
bin=target/release/crossnorm
mkdir -p figures/fig6b-critics
for spec in $runs; do
  preset=${spec%%:*}; steps=${spec##*:}
  tag="$preset-$steps"; [ "$seed" = 0 ] || tag="$tag-s$seed"; run="$out/runs/$tag"
  if [ ! -f "$run/checkpoint.bin" ] || [ ! -d "$run/buffer" ]; then
    ckpt=$(( steps / 10 < 10000 ? steps / 10 : 10000 ))
    nice -n 10 $bin train --preset "$preset" --critic-hidden 256,256 --actor-hidden 256,256 \
      --env Walker2d-v5 --steps "$steps" --seed "$seed" --checkpoint-every "$ckpt" \
      --eval-every $(( steps / 2 )) --save-buffer --quiet --out "$run"
  fi
  $bin features --run "$run" --out "$out/$tag/features"
  $bin features --run "$run" --feature-norm layernorm --out "$out/$tag/features-layernorm"
  for variant in default joint-std layernorm; do
    problem="$out/$tag/features/problem.json"; extra=()
    case $variant in
      joint-std) extra=(--scale joint-std) ;;
      layernorm) problem="$out/$tag/features-layernorm/problem.json" ;;
    esac
    nice -n 10 $bin phase-diagram --problem "$problem" --alpha "-1:2:$grid" --beta "-1:2:$grid" \
      "${extra[@]}" --out "$out/$tag/$variant"
    cp "$out/$tag/$variant/heatmap.png" "figures/fig6b-critics/$tag-$variant.png"
  done
done
echo "figures/fig6b-critics updated from $out"
