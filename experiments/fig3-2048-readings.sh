#!/usr/bin/env bash
# TD3 CrossNorm 2048 (Fig. 3; Table 1's note: "a forward pass of batch size 2048 only to
# get the mean and variance of the batch for normalization, while the training was
# conducted with batch size 256"): which reading of that statistics batch keeps the
# critic stable. Four variants, short runs, one table of each run's logged critic loss
# and its evaluations:
#
#   grad-256   td3-crossnorm: the 256-row batch's own statistics, gradient through them
#   held-256   td3-crossnorm-2048 --stats-batch 256: those statistics (of the same 256
#              rows) held as constants, no gradient through them
#   held-2048  td3-crossnorm-2048, the preset: the 2 × 2048 rows' statistics held as
#              constants
#   grad-2048  td3-crossnorm-2048 --stats-grad true: the 256 rows' loss inside one
#              train-mode pass over the 2 × 2048 rows, gradient through the statistics
#
# grad-256 and held-2048 are Fig. 3 presets: where a Fig. 3 run of the same env and seed
# has finished at least STEPS steps (its `finished` marker; FIG3=experiments/results/fig3),
# its first STEPS steps are used, which is the run this script would train (a run does
# not depend on its total steps); otherwise it is trained here.
#
# Knobs: STEPS=20000, SEEDS=2, ENVS=Hopper-v5, JOBS=$(nproc), THREADS=1 (per run),
# RESULTS (runs go to RESULTS/fig3-2048-readings/ENV/VARIANT/sK/), FIG3,
# OUT=figures/fig3-2048-readings.md, TRAIN_ARGS (extra flags for every run trained
# here), CROSSNORM. Re-running skips finished runs and resumes interrupted ones, as the
# figure scripts do.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

STEPS=${STEPS:-20000}
SEEDS=${SEEDS:-2}
ENVS=${ENVS:-Hopper-v5}
JOBS=${JOBS:-$(nproc)}
THREADS=${THREADS:-1}
RESULTS=${RESULTS:-experiments/results}
FIG3=${FIG3:-$RESULTS/fig3}
OUT=${OUT:-figures/fig3-2048-readings.md}
TRAIN_ARGS=${TRAIN_ARGS:-}
# shellcheck source=lib/runs.sh
source experiments/lib/runs.sh
require_positive fig3-2048-readings STEPS SEEDS JOBS THREADS
setup_runs

variants=(grad-256 held-256 held-2048 grad-2048)
preset_of() { case $1 in grad-256) echo td3-crossnorm ;; *) echo td3-crossnorm-2048 ;; esac; }
flags_of() {
  case $1 in
    held-256) echo "--stats-batch 256" ;;
    grad-2048) echo "--stats-grad true" ;;
    *) echo "" ;;
  esac
}

# The run directory of each (env, variant, seed), and the jobs to train.
declare -A dir_of
jobs=()
for env in $ENVS; do
  for v in "${variants[@]}"; do
    for ((seed = 0; seed < SEEDS; seed++)); do
      fig3_dir=$FIG3/$env/$(preset_of "$v")/s$seed
      # A variant without flags of its own is a Fig. 3 preset.
      if [ -z "$(flags_of "$v")" ] && finished_run "$fig3_dir"; then
        dir_of[$env/$v/$seed]=$fig3_dir
        continue
      fi
      d=$RESULTS/fig3-2048-readings/$env/$v/s$seed
      dir_of[$env/$v/$seed]=$d
      jobs+=("$env $(preset_of "$v") $seed $d $(flags_of "$v") $TRAIN_ARGS")
    done
  done
done
if [ "${#jobs[@]}" -gt 0 ]; then
  echo "fig3-2048-readings: ${#jobs[@]} runs to train or check, $STEPS steps, $JOBS in parallel"
  status=0
  # No trailing blank: xargs -L would join such a line with the next.
  printf '%s\n' "${jobs[@]}" | sed 's/[[:space:]]*$//' |
    xargs -P "$JOBS" -L 1 bash -c 'run_with_flags "$@"' _ || status=$?
  if [ "$status" -ne 0 ]; then
    echo "fig3-2048-readings: some runs failed (above); rerun this script to continue them" >&2
    exit 1
  fi
fi

# The table: per run, the median and the largest logged critic loss (log rows up to
# STEPS) and the evaluations up to STEPS.
mkdir -p "$(dirname "$OUT")"
tmp=$OUT.tmp
{
  echo "| env | variant | seed | critic loss, median | critic loss, largest (step) | evaluations (step: mean return) | run |"
  echo "|---|---|---|---|---|---|---|"
  for env in $ENVS; do
    for v in "${variants[@]}"; do
      for ((seed = 0; seed < SEEDS; seed++)); do
        d=${dir_of[$env/$v/$seed]}
        loss=$(awk -F, -v s="$STEPS" 'NR > 1 && $1 <= s && $3 != "" { print $1, $3 }' "$d/log.csv" |
          sort -g -k2 | awk '{ step[NR] = $1; v[NR] = $2 }
            END { if (NR == 0) { print "– | –"; exit }
                  m = (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2
                  printf "%.1f | %.1f (%d)", m, v[NR], step[NR] }')
        evals=$(awk -F, -v s="$STEPS" 'NR > 1 && $1 <= s { printf "%s%d: %.0f", sep, $1, $2; sep = ", " }' "$d/evaluations.csv")
        echo "| $env | $v | $seed | $loss | $evals | \`$d\` |"
      done
    done
  done
} >"$tmp"
mv "$tmp" "$OUT"
cat "$OUT"
