#!/usr/bin/env bash
# CrossNorm paper, Fig. 1: BatchNorm and LayerNorm applied to DDPG, all with target
# networks (Table 1 rows DDPG, DDPG with LayerNorm, DDPG with BatchNorm).
# Knobs (STEPS, SEEDS, ENVS, JOBS, ...) and resuming: see experiments/lib/figure.sh.
# Example: STEPS=100000 SEEDS=3 ENVS="Hopper-v5 Walker2d-v5" experiments/fig1.sh
figure=fig1
presets=(ddpg ddpg-layernorm ddpg-batchnorm)
reference=ddpg
pairs=(ddpg-layernorm:ddpg ddpg-batchnorm:ddpg)
source "$(dirname "$0")/lib/figure.sh"
