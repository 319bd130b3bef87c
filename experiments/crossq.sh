#!/usr/bin/env bash
# CrossQ (issue 39): the `crossq-256` preset against sb3-contrib's CrossQ at the same
# settings (benches/peers/sb3_crossq.py, runs named `sb3-crossq-256`), on the same envs,
# seeds and evaluation protocol; then `plot curves` and `crossnorm report` over both
# (IQM final and AUC with intervals, P(crossq-256 > sb3-crossq-256)).
#
# Knobs (environment variables):
#   STEPS=100000   env steps per run (5000 of them random, the presets' learning starts)
#   SEEDS=3        seeds 0..SEEDS-1
#   ENVS="Hopper-v5 Walker2d-v5"
#   PEER_PY        Python with sb3-contrib, stable-baselines3, PyTorch and
#                  gymnasium[mujoco] (default: $CROSSNORM_PEER_PYTHON, else python3)
#   RESULTS=experiments/results   runs go to RESULTS/crossq/ENV/PRESET/sK/
#   FIG_OUT=figures/crossq        curves-ENV.png/.svg, report.{csv,md,json}, intervals.png/.svg
#   REPS=10000     bootstrap resamples of the report
#   TRAIN=1        TRAIN=0 trains nothing and draws from the finished runs
#   CROSSNORM=...  the binary (default: built here with --features python)
#
# One run at a time, single-threaded (PyTorch's OpenMP threads spin on a busy machine).
# Re-running continues: a run with a `finished` marker of at least STEPS is skipped; a
# crossnorm run with a checkpoint is resumed (to the bytes of an uninterrupted run); a
# peer run that did not finish starts again (sb3-contrib's runs do not resume).
set -euo pipefail
cd "$(dirname "$0")/.."

STEPS=${STEPS:-100000}
SEEDS=${SEEDS:-3}
ENVS=${ENVS:-"Hopper-v5 Walker2d-v5"}
PEER_PY=${PEER_PY:-${CROSSNORM_PEER_PYTHON:-python3}}
RESULTS=${RESULTS:-experiments/results}
FIG_OUT=${FIG_OUT:-figures/crossq}
REPS=${REPS:-10000}
TRAIN=${TRAIN:-1}
THREADS=1
TRAIN_ARGS=""
if [ "$TRAIN" != 0 ] && [ "$TRAIN" != 1 ]; then
  echo "crossq: TRAIN=$TRAIN: expected 0 or 1" >&2
  exit 2
fi
# shellcheck source=lib/runs.sh
source experiments/lib/runs.sh
require_positive crossq STEPS SEEDS REPS
setup_runs

ours=crossq-256
peer=sb3-crossq-256

# One sb3-contrib run: skipped when finished, else started afresh.
run_peer() {
  local env=$1 seed=$2 dir=$3
  if finished_run "$dir"; then
    echo "skip    $dir (finished at $(cat "$dir/finished") steps)"
    return 0
  fi
  rm -rf "$dir"
  mkdir -p "$dir"
  "$PEER_PY" benches/peers/sb3_crossq.py --env "$env" --steps "$STEPS" --start 5000 \
    --actor-hidden 256,256 --critic-hidden 256,256 --batch-size 256 --lr 1e-3 \
    --beta1 0.5 --beta2 0.999 --policy-delay 3 --renorm-start 100000 --threads 1 \
    --seed "$seed" --eval-every 5000 --eval-episodes 10 --name "$peer" \
    --out "$dir" >"$dir.train.out" 2>&1 || {
    echo "FAILED  $dir (see $dir.train.out)"; return 1; }
  mv "$dir.train.out" "$dir/train.out"
  echo "start   $dir"
}

dirs=()
for env in $ENVS; do
  for preset in $ours $peer; do
    for ((seed = 0; seed < SEEDS; seed++)); do
      dirs+=("$RESULTS/crossq/$env/$preset/s$seed")
    done
  done
done
if [ "$TRAIN" = 1 ]; then
  for ((seed = 0; seed < SEEDS; seed++)); do
    for env in $ENVS; do
      run_one "$env" "$ours" "$seed" "$RESULTS/crossq/$env/$ours/s$seed"
      run_peer "$env" "$seed" "$RESULTS/crossq/$env/$peer/s$seed"
    done
  done
fi
finished=()
for d in "${dirs[@]}"; do
  if finished_run "$d"; then
    finished+=("$d")
  else
    echo "missing $d"
  fi
done
if [ "${#finished[@]}" -eq 0 ]; then
  echo "crossq: no run has finished $STEPS steps under $RESULTS/crossq" >&2
  exit 1
fi
mkdir -p "$FIG_OUT"
"$CROSSNORM" plot curves "${finished[@]}" --out "$FIG_OUT"
"$CROSSNORM" report "${finished[@]}" --out "$FIG_OUT" --reps "$REPS" --at-step "$STEPS" \
  --reference "$peer" --pair "$ours:$peer"
