#!/usr/bin/env bash
# The fraction of random MDPs each expected update diverges on, without recentering
# (α = β = 0) and with it (CrossNorm ½–½, CrossRenorm 0.99–0.01), with 95 % Wilson
# intervals: `stress --algorithm A` over the dense, sparse and star families (7 states,
# 2 actions, 4 features, η = 1e-3, γ = 0.99), COUNT MDPs per family.
# Usage: experiments/stress-algorithms.sh [OUT_DIR] [COUNT]   (default out/stress-algorithms, 2000)
# Writes figures/algorithms/stress-table.md.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/stress-algorithms}; count=${2:-2000}
cargo build --release --quiet
bin=target/release/crossnorm
runs=("td0|" "td-lambda-0.9|--algorithm td-lambda --trace-decay 0.9" "etd|--algorithm etd"
  "tdc|--algorithm tdc" "gtd2|--algorithm gtd2" "target-tau0.005|--algorithm target"
  "target-tau0.05|--algorithm target --tau 0.05")
table=figures/algorithms/stress-table.md
{
  echo "| algorithm | family | diverging at (0, 0) | at CrossNorm (½, ½) | at CrossRenorm (0.99, 0.01) |"
  echo "|---|---|---|---|---|"
} >"$table.tmp"
for r in "${runs[@]}"; do
  name=${r%%|*}; flags=${r#*|}
  # shellcheck disable=SC2086
  $bin stress --family dense,sparse,star --states 7 --features 4 --count "$count" $flags \
    --out "$out/$name" >/dev/null
  python3 - "$out/$name/summary.json" "$name" >>"$table.tmp" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
for fam in s["families"]:
    pts = {p["name"]: p for p in fam["points"]}
    def cell(n):
        p = pts[n]
        lo, hi = p["ci95"]
        return f'{p["fraction_diverging"]:.3f} [{lo:.3f}, {hi:.3f}]'
    print(f'| {sys.argv[2]} | {fam["family"]} | {cell("none")} | {cell("crossnorm")} | {cell("crossrenorm")} |')
PY
done
mv "$table.tmp" "$table"
echo "$table updated from $out"
