#!/usr/bin/env bash
# CrossNorm paper, Fig. 3: TD3 with CrossNorm, CrossNorm 2048 and CrossRenorm, all with
# batch 256 (Table 1 rows TD3, TD3 w/o TN w/ LayerNorm, TD3 CrossNorm, TD3 CrossNorm 2048,
# TD3 CrossRenorm). Knobs and resuming: see experiments/lib/figure.sh.
figure=fig3
presets=(td3 td3-no-tn-layernorm td3-crossnorm td3-crossnorm-2048 td3-crossrenorm)
reference=td3
pairs=(td3-crossrenorm:td3 td3-crossnorm-2048:td3 td3-crossnorm:td3)
source "$(dirname "$0")/lib/figure.sh"
