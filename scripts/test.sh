#!/usr/bin/env bash
# The whole test suite on a fresh machine: the Python side (gymnasium[mujoco], numpy)
# into .venv with pip, then every Rust test, the MuJoCo ones included.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
.venv/bin/pip install --quiet --disable-pip-version-check -r requirements.txt
cargo test --release --features python "$@"
