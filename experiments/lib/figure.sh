# Shared driver of experiments/fig{1,2,3,4,7,8}.sh (sourced, not run): trains every
# (env, preset, seed) of one figure, one single-threaded run per core in parallel,
# then draws the learning curves (`crossnorm plot curves`) and the statistics
# (`crossnorm report`).
#
# The sourcing script sets:  figure (name), presets (array), reference (preset that
# normalizes the across-env IQM), pairs (array of A:B for the probability of improvement).
#
# Knobs (environment variables):
#   STEPS=1000000   env steps per run
#   SEEDS=10        seeds 0..SEEDS-1
#   ENVS="HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5"
#   JOBS=$(nproc)   runs in parallel
#   THREADS=1       threads per run (JOBS=1 THREADS=2 for a last run on two cores; the
#                   run is the same bit for bit at any thread count)
#   RESULTS=experiments/results   runs go to RESULTS/FIGURE/ENV/PRESET/sK/
#   FIG_OUT=figures/FIGURE        curves-ENV.png/.svg, report.{csv,md,json}, intervals.png/.svg
#   REPS=10000      bootstrap resamples of the report
#   TRAIN_ARGS=""   extra `crossnorm train` flags for new runs (e.g. smaller networks)
#   CROSSNORM=...   the binary (default: built here with --features python)
#   TRAIN=1         TRAIN=0 trains nothing: the figure and the report are drawn from the
#                   runs that have finished (at least STEPS steps) and the others are
#                   listed as missing, so a sweep that takes days can be looked at
#                   while it runs
#
# Re-running continues: a run directory with a `finished` marker (the step count it
# reached) of at least STEPS is skipped; one with a checkpoint is resumed
# (`train --resume`, which reproduces the uninterrupted run); anything else starts
# afresh. A failed run is reported at the end (its train.out holds the error) and
# the figure is not drawn.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."

STEPS=${STEPS:-1000000}
SEEDS=${SEEDS:-10}
ENVS=${ENVS:-"HalfCheetah-v5 Hopper-v5 Walker2d-v5 Ant-v5"}
JOBS=${JOBS:-$(nproc)}
THREADS=${THREADS:-1}
RESULTS=${RESULTS:-experiments/results}
FIG_OUT=${FIG_OUT:-figures/$figure}
REPS=${REPS:-10000}
TRAIN_ARGS=${TRAIN_ARGS:-}
TRAIN=${TRAIN:-1}
if [ "$TRAIN" != 0 ] && [ "$TRAIN" != 1 ]; then
  echo "$figure: TRAIN=$TRAIN: expected 0 or 1" >&2
  exit 2
fi
# The working directory is the repository root (above).
# shellcheck source=runs.sh
source experiments/lib/runs.sh
require_positive "$figure" STEPS SEEDS JOBS THREADS REPS
setup_runs

# Runs are started seed by seed (seed 0 of every env and preset, then seed 1, ...), so
# that a sweep stopped early has a first look at every curve rather than all seeds of
# the first few; the figure and report take the runs in (env, preset, seed) order.
dirs=()
jobs=()
for env in $ENVS; do
  for preset in "${presets[@]}"; do
    for ((seed = 0; seed < SEEDS; seed++)); do
      dirs+=("$RESULTS/$figure/$env/$preset/s$seed")
    done
  done
done
for ((seed = 0; seed < SEEDS; seed++)); do
  for env in $ENVS; do
    for preset in "${presets[@]}"; do
      jobs+=("$env $preset $seed $RESULTS/$figure/$env/$preset/s$seed")
    done
  done
done
if [ "$TRAIN" = 1 ]; then
  echo "$figure: ${#jobs[@]} runs (${presets[*]}) on $ENVS, $SEEDS seeds, $STEPS steps, $JOBS in parallel"
  status=0
  printf '%s\n' "${jobs[@]}" | xargs -P "$JOBS" -L 1 bash -c 'run_one "$@"' _ || status=$?
  if [ "$status" -ne 0 ]; then
    echo "$figure: some runs failed (above); rerun this script to continue them" >&2
    exit 1
  fi
else
  # Draw only: keep the runs that reached STEPS, list the rest.
  finished=()
  for d in "${dirs[@]}"; do
    if finished_run "$d"; then
      finished+=("$d")
    else
      echo "missing $d"
    fi
  done
  echo "$figure: TRAIN=0: drawing ${#finished[@]} of ${#dirs[@]} runs (the finished ones)"
  if [ "${#finished[@]}" -eq 0 ]; then
    echo "$figure: TRAIN=0: no run of ${presets[*]} on $ENVS has finished $STEPS steps under $RESULTS/$figure" >&2
    exit 1
  fi
  dirs=("${finished[@]}")
fi

mkdir -p "$FIG_OUT"
"$CROSSNORM" plot curves "${dirs[@]}" --out "$FIG_OUT"
report_args=(--out "$FIG_OUT" --reps "$REPS" --at-step "$STEPS" --reference "$reference")
for p in "${pairs[@]}"; do report_args+=(--pair "$p"); done
"$CROSSNORM" report "${dirs[@]}" "${report_args[@]}"
