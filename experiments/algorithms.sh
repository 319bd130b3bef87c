#!/usr/bin/env bash
# Beyond TD(0) on Baird's counterexample: ln V̄ after T = 50 000 expected updates
# (η = 1e-3, γ = 0.99) over α, β ∈ [−1, 2] (201 × 201) for each algorithm of
# `phase-diagram --algorithm` (docs/method.md, "Algorithms beyond TD(0)"), and the
# verdict counts and the (0, 0) point of each in one table (docs/results.md).
# Usage: experiments/algorithms.sh [OUT_DIR]   (default out/algorithms); copies the PNGs
# to figures/algorithms/ and writes figures/algorithms/table.md.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/algorithms}
# CROSSNORM: a crossnorm binary to use instead of building one here.
bin=${CROSSNORM:-}
if [ -z "$bin" ]; then
  cargo build --release --quiet
  bin=target/release/crossnorm
fi
mkdir -p figures/algorithms
runs=(
  "td0|"
  "td-lambda-0.9|--algorithm td-lambda --trace-decay 0.9"
  "etd-0|--algorithm etd"
  "etd-0.9|--algorithm etd --trace-decay 0.9"
  "tdc|--algorithm tdc"
  "gtd2|--algorithm gtd2"
  "target-tau0.005|--algorithm target"
  "target-tau0.05|--algorithm target --tau 0.05"
  "target-period100|--algorithm target --target-period 100"
)
table=figures/algorithms/table.md
{
  echo "| run | flags | converge | diverge | marginal | (0, 0) | (½, ½) | (0.99, 0.01) |"
  echo "|---|---|---|---|---|---|---|---|"
} >"$table.tmp"
for r in "${runs[@]}"; do
  name=${r%%|*}
  flags=${r#*|}
  # shellcheck disable=SC2086
  $bin phase-diagram --problem baird $flags --out "$out/$name" >/dev/null
  cp "$out/$name/heatmap.png" "figures/algorithms/baird-$name.png"
  python3 - "$out/$name/summary.json" "$name" "$flags" >>"$table.tmp" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
pts = {p["name"]: p for p in s["points"]}
def cell(n):
    p = pts[n]
    return f'{p["verdict"]} ({p["rate"]:.2e})'
names = [p["name"] for p in s["points"]]
flags = sys.argv[3] or "(default)"
print(f'| {sys.argv[2]} | `{flags}` | {s["converging"]} | {s["diverging"]} | {s["marginal"]} | '
      + " | ".join(cell(n) for n in names[:3]) + " |")
PY
done
mv "$table.tmp" "$table"
echo "figures/algorithms/*.png and $table updated from $out"
