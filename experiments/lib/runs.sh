# The run functions shared by the experiment scripts (sourced, not run, from the
# repository root). The run functions read CROSSNORM (the binary), STEPS, THREADS and
# TRAIN_ARGS from the environment and are exported for `xargs ... bash -c`.

# Exits 2 with "SCRIPT: KNOB=value: expected a positive integer" unless every knob named
# after SCRIPT ($1) holds one.
require_positive() {
  local script=$1 knob
  shift
  for knob in "$@"; do
    if ! [[ ${!knob} =~ ^[1-9][0-9]*$ ]]; then
      echo "$script: $knob=${!knob}: expected a positive integer" >&2
      exit 2
    fi
  done
}

# The binary (CROSSNORM; built here with --features python when unset), exported with
# STEPS, THREADS and TRAIN_ARGS for the runs. THREADS (default 1) is each run's
# `--threads`: the parallelism is across runs, but with fewer runs left than cores
# (JOBS=1 THREADS=2) a run's twin critics take a thread each. A run is the same bit for
# bit at any thread count (tests/rl_train.rs), so a run may be resumed with another.
setup_runs() {
  if [ -z "${CROSSNORM:-}" ]; then
    cargo build --release --quiet --features python
    CROSSNORM=target/release/crossnorm
  fi
  export CROSSNORM STEPS THREADS TRAIN_ARGS
  export RAYON_NUM_THREADS=1 OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1
}

# Whether the run in $1 has finished at least STEPS steps (its `finished` marker).
finished_run() {
  [ -f "$1/finished" ] && [ "$(cat "$1/finished")" -ge "$STEPS" ]
}
export -f finished_run

# One (env, preset, seed): skip, resume or start; prints what it did.
run_one() {
  local env=$1 preset=$2 seed=$3 dir=$4
  if finished_run "$dir"; then
    echo "skip    $dir (finished at $(cat "$dir/finished") steps)"
    return 0
  fi
  mkdir -p "$dir"
  local how
  if [ -f "$dir/checkpoint.bin" ]; then
    how=resume
    rm -f "$dir/finished"
    "$CROSSNORM" --threads "$THREADS" train --quiet --resume "$dir" --steps "$STEPS" >"$dir/train.out" 2>&1 || {
      echo "FAILED  $dir (resume; see $dir/train.out)"; return 1; }
  else
    how=start
    # No checkpoint and not finished: nothing to keep. `train --out` refuses a directory
    # that holds a run, so the files of the one that stopped early go first.
    rm -f "$dir/finished" "$dir/config.json" "$dir/evaluations.csv" "$dir/log.csv"
    # shellcheck disable=SC2086  # TRAIN_ARGS is a list of flags
    "$CROSSNORM" --threads "$THREADS" train --quiet --preset "$preset" --env "$env" --steps "$STEPS" \
      --seed "$seed" --out "$dir" $TRAIN_ARGS >"$dir/train.out" 2>&1 || {
      echo "FAILED  $dir (start; see $dir/train.out)"; return 1; }
  fi
  echo "$STEPS" >"$dir/finished.tmp" && mv "$dir/finished.tmp" "$dir/finished"
  echo "$how   $dir"
}
export -f run_one

# run_one with the flags after its four arguments as TRAIN_ARGS (one job line per run:
# `ENV PRESET SEED DIR FLAG...`).
run_with_flags() {
  local env=$1 preset=$2 seed=$3 dir=$4
  shift 4
  TRAIN_ARGS="$*" run_one "$env" "$preset" "$seed" "$dir"
}
export -f run_with_flags
