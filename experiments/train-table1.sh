#!/usr/bin/env bash
# CrossNorm paper, Table 1 / Figures 1–4: every Table 1 preset on the MuJoCo v5 tasks,
# N seeds each, then the learning curves (mean ± ½ std across seeds, smoothed).
# Needs the Python bridge (.venv with gymnasium[mujoco]). 1M steps per run is the
# paper's budget; expect hours per run on one core — pass fewer steps to try it out.
# Usage: experiments/train-table1.sh [OUT_DIR] [STEPS] [SEEDS] [ENVS...]
#   default: out/table1 1000000 5 Walker2d-v5 Hopper-v5 HalfCheetah-v5 Ant-v5
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/table1}; steps=${2:-1000000}; seeds=${3:-5}; shift $(( $# < 3 ? $# : 3 ))
envs=("$@"); [ ${#envs[@]} -gt 0 ] || envs=(Walker2d-v5 Hopper-v5 HalfCheetah-v5 Ant-v5)
cargo build --release --quiet --features python
bin=target/release/crossnorm
presets=(ddpg ddpg-layernorm ddpg-batchnorm ddpg-no-tn ddpg-no-tn-layernorm ddpg-crossnorm
         td3 td3-no-tn-layernorm td3-crossnorm td3-crossnorm-2048 td3-crossrenorm sac)
for env in "${envs[@]}"; do
  for p in "${presets[@]}"; do
    for ((s = 0; s < seeds; s++)); do
      dir="$out/$env/$p/s$s"
      if [ -f "$dir/checkpoint.bin" ]; then
        $bin train --quiet --resume "$dir" --steps "$steps"      # continue an interrupted run
      else
        $bin train --quiet --preset "$p" --env "$env" --steps "$steps" --seed "$s" --out "$dir"
      fi
    done
  done
  $bin plot curves "$out/$env"/*/s* --out "$out/figures"
done
