#!/usr/bin/env bash
# CrossNorm paper, Figure 5: DDPG without target networks trained on a fixed Walker2d
# buffer only (no env steps), ln mean |Q| over a fixed batch of 1024 (s, a), for no
# critic normalization, CrossNorm (α = ½) and mean-only CrossNorm; mean and min–max
# over seeds. Usage: experiments/fig5.sh [RUN_DIR] [UPDATES] [SEEDS] [OUT_DIR]
#   RUN_DIR from experiments/walker-buffer.sh (default out/walker-buffer-1M, the paper's
#   1M buffer, made with `experiments/walker-buffer.sh out/walker-buffer-1M 1000000` if
#   absent, about 2 h on two cores; a RUN_DIR ending in -100k or -20k is made at that size);
#   defaults 20 000 updates and 3 seeds per variant (about 11 min on two cores on the 1M buffer).
set -euo pipefail
cd "$(dirname "$0")/.."
run=${1:-out/walker-buffer-1M}; updates=${2:-20000}; seeds=${3:-3}; out=${4:-out/fig5}
if [ ! -d "$run/buffer" ]; then
  case "$run" in
    *-20k) experiments/walker-buffer.sh "$run" 20000 ;;
    *-100k) experiments/walker-buffer.sh "$run" 100000 ;;
    *) experiments/walker-buffer.sh "$run" 1000000 ;;
  esac
fi
cargo build --release --quiet --features python
target/release/crossnorm fixed-buffer --buffer "$run/buffer" --updates "$updates" --seeds "$seeds" \
  --log-every 250 --critic-hidden 256,256 --out "$out"
cp "$out/fixed-buffer.png" figures/fig5-walker-fixed-buffer.png
echo "figures/fig5-walker-fixed-buffer.png updated from $out"
