#!/usr/bin/env bash
# CrossNorm paper, Fig. 8 (appendix): DDPG CrossNorm against DDPG with batch
# renormalization, both without target networks (caption; not in Table 1).
# Knobs and resuming: see experiments/lib/figure.sh.
figure=fig8
presets=(ddpg-crossnorm ddpg-batchrenorm-no-tn)
reference=ddpg-crossnorm
pairs=(ddpg-crossnorm:ddpg-batchrenorm-no-tn)
source "$(dirname "$0")/lib/figure.sh"
