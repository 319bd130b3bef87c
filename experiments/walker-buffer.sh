#!/usr/bin/env bash
# The Walker2d-v5 replay buffer and trained critic for Fig. 5 / Fig. 6(b): TD3 with a
# 256-256 critic (no normalization, so the last-layer features are raw ReLU features),
# buffer exported as .npy (RUN/buffer) and the networks in RUN/checkpoint.bin.
# Usage: experiments/walker-buffer.sh [OUT_DIR] [STEPS] [SEED]
#   default out/walker-buffer, 1 000 000 steps (the paper's 1M buffer), seed 0.
#   On two cores: 20k steps take about 3 min, 100k about 15 min, 1M about 2 h.
# The checkpoint is written at the first episode end after every CKPT steps, so the
# critic is at most CKPT steps older than the buffer's last transition.
# The preset is `td3-fig4` (Table 1's Fig. 4 TD3 row: batch 100), the setting the committed
# Fig. 5 and Fig. 6(b) figures were trained with; `td3` is the Fig. 3 row, batch 256.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/walker-buffer}; steps=${2:-1000000}; seed=${3:-0}
ckpt=$(( steps / 10 < 10000 ? steps / 10 : 10000 ))
cargo build --release --quiet --features python
target/release/crossnorm train --preset td3-fig4 --critic-hidden 256,256 --actor-hidden 256,256 \
  --env Walker2d-v5 --steps "$steps" --seed "$seed" --checkpoint-every "$ckpt" \
  --eval-every $(( steps / 5 )) --save-buffer --quiet --out "$out"
