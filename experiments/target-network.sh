#!/usr/bin/env bash
# The paper's thesis in the linear setting: where a target network stabilizes expected
# TD(0), where recentering alone does, and whether recentering makes the target network
# unnecessary. `phase-diagram --algorithm target` over (η, τ) without recentering
# (α = β = 0) and over (α, τ) at η = 1e-3 and β = 0, T = 50 000, for Baird,
# random-baird (k = 8, uniform, seed 1) and, when a problem file is given, a Walker2d
# critic's last-layer features (experiments/walker-buffer.sh, then `features`).
# Usage: experiments/target-network.sh [OUT_DIR] [WALKER_PROBLEM_JSON] [WALKER_GRID]
#   defaults out/target-network, no Walker2d problem, an 11 × 11 Walker2d grid
#   (about 2 s a pixel for its 514-dimensional map on two cores).
# Copies the PNGs to figures/algorithms/ and writes figures/algorithms/target-table.md.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/target-network}; walker=${2:-}; wgrid=${3:-11}
# CROSSNORM: a crossnorm binary to use instead of building one here.
bin=${CROSSNORM:-}
if [ -z "$bin" ]; then
  cargo build --release --quiet
  bin=target/release/crossnorm
fi
run() { # NAME PROBLEM FLAGS...
  local name=$1 problem=$2
  shift 2
  $bin phase-diagram --problem "$problem" --algorithm target "$@" --out "$out/$name" >/dev/null
  cp "$out/$name/heatmap.png" "figures/algorithms/$name.png"
}
run baird-target-eta-tau baird --eta log:1e-4:1e-1:61 --tau log:1e-3:1:61
run baird-target-alpha-tau baird --alpha=-1:2:61 --tau log:1e-3:1:61
rb=mdps/random-baird-k8-uniform-s1.json
run random-baird-k8-target-eta-tau "$rb" --eta log:1e-4:1e-1:61 --tau log:1e-3:1:61
run random-baird-k8-target-alpha-tau "$rb" --alpha=-1:2:61 --tau log:1e-3:1:61
names=(baird-target-eta-tau baird-target-alpha-tau random-baird-k8-target-eta-tau
  random-baird-k8-target-alpha-tau)
if [ -n "$walker" ]; then
  run walker-target-eta-tau "$walker" --eta "log:1e-4:1e-1:$wgrid" --tau "log:1e-3:1:$wgrid"
  run walker-target-alpha-tau "$walker" --alpha="-1:2:$wgrid" --tau "log:1e-3:1:$wgrid"
  names+=(walker-target-eta-tau walker-target-alpha-tau)
fi
table=figures/algorithms/target-table.md
# Rows of diagrams not drawn by this invocation (the Walker2d ones without a problem
# file) are kept from the existing table.
python3 - "$table" "$out" "${names[@]}" <<'PY'
import json, os, sys
table, out, names = sys.argv[1], sys.argv[2], sys.argv[3:]
rows = {}
if os.path.exists(table):
    for line in open(table).read().splitlines()[2:]:
        rows[line.split("|")[1].strip()] = line
for n in names:
    s = json.load(open(os.path.join(out, n, "summary.json")))
    rows[n] = f"| {n} | {s['converging']} | {s['diverging']} | {s['marginal']} | {s['floor']:.1f} |"
with open(table + ".tmp", "w") as f:
    f.write("| diagram | converge | diverge | marginal | floor |\n|---|---|---|---|---|\n")
    f.write("".join(r + "\n" for r in rows.values()))
os.replace(table + ".tmp", table)
PY
echo "figures/algorithms/*target*.png and $table updated from $out"
