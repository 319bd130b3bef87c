#!/usr/bin/env bash
# CrossNorm paper, Fig. 4: TD3 CrossRenorm against TD3 (batch 100) and SAC (Table 1 rows
# TD3, SAC, TD3 CrossRenorm of Fig. 4). The paper ran this figure on the -v2 envs; the
# default envs here are -v5 like every other figure (set ENVS to change).
# Knobs and resuming: see experiments/lib/figure.sh.
figure=fig4
presets=(td3-fig4 sac td3-crossrenorm)
reference=td3-fig4
pairs=(td3-crossrenorm:td3-fig4 td3-crossrenorm:sac)
source "$(dirname "$0")/lib/figure.sh"
