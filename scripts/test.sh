#!/usr/bin/env bash
# The whole test suite on a fresh machine: the Python side (gymnasium[mujoco], numpy,
# pytest, matplotlib) into .venv with pip, then every Rust test, the MuJoCo ones included,
# then the Python package (python/, built by maturin through pip) and its pytest suite,
# which compares it with the CLI binary cargo has just built.
#
# The Slurm tests (tests/sweep_slurm.rs) need a cluster, so they are #[ignore]d: the
# cargo test run lists them as ignored. With CROSSNORM_SLURM=1 a second step runs them
# (--include-ignored) against the cluster SLURM_CONF names, and they fail if it does
# not answer. .ci/run starts a cluster (scripts/slurm-cluster.sh) and sets both.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
# On a CPU with AVX-512 the SIMD parity tests must compare the AVX-512 kernels with the
# portable code; without this they would skip (and report it) rather than fail.
if grep -qw avx512f /proc/cpuinfo 2>/dev/null; then
  export CROSSNORM_REQUIRE_SIMD_TESTS=1
fi
if [ "${CROSSNORM_SLURM:-}" != 1 ]; then
  echo "test.sh: CROSSNORM_SLURM is not 1: the Slurm sweep tests stay ignored (.ci/run runs them on a real cluster)" >&2
fi
cargo test --release --features python "$@"
if [ "${CROSSNORM_SLURM:-}" = 1 ]; then
  cargo test --release --features python --test sweep_slurm -- --include-ignored
fi
.venv/bin/pip install --quiet --disable-pip-version-check ./python
.venv/bin/python -m pytest -q tests/python
