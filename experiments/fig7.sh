#!/usr/bin/env bash
# CrossNorm paper, Fig. 7 (appendix): TD3 CrossRenorm at α = 0.99 against α = 1.0 and
# batch renormalization, all without target networks (caption; not in Table 1).
# Knobs and resuming: see experiments/lib/figure.sh.
figure=fig7
presets=(td3-crossrenorm td3-crossrenorm-alpha1 td3-batchrenorm-no-tn)
reference=td3-crossrenorm
pairs=(td3-crossrenorm:td3-crossrenorm-alpha1 td3-crossrenorm:td3-batchrenorm-no-tn)
source "$(dirname "$0")/lib/figure.sh"
