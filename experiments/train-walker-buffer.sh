#!/usr/bin/env bash
# The Walker2d replay buffer and critic for the linear half: TD3 CrossNorm on
# Walker2d-v5, with the buffer exported as .npy (obs, action, reward, next_obs,
# not_done). Usage: experiments/train-walker-buffer.sh [OUT_DIR] [STEPS] [SEED]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/walker-buffer}; steps=${2:-1000000}; seed=${3:-0}
cargo build --release --quiet --features python
target/release/crossnorm train --preset td3-crossnorm --env Walker2d-v5 --steps "$steps" --seed "$seed" --save-buffer --out "$out"
