#!/usr/bin/env bash
# CrossNorm paper, Fig. 2: DDPG CrossNorm without target networks against DDPG with and
# without them (Table 1 rows DDPG, DDPG w/o TN, DDPG w/o TN w/ LayerNorm, DDPG CrossNorm).
# Knobs (STEPS, SEEDS, ENVS, JOBS, ...) and resuming: see experiments/lib/figure.sh.
figure=fig2
presets=(ddpg ddpg-no-tn ddpg-no-tn-layernorm ddpg-crossnorm)
reference=ddpg
pairs=(ddpg-crossnorm:ddpg ddpg-no-tn-layernorm:ddpg ddpg-no-tn:ddpg)
source "$(dirname "$0")/lib/figure.sh"
