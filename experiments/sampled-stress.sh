#!/usr/bin/env bash
# stress --sampled: how often recentering by each minibatch's own mean (B = 256, and
# B = 16) breaks a random MDP that the exact mean keeps stable under the same
# minibatches: dense and star families, n = 7, k = 8, 500 MDPs each, the paper's
# points, 4 seeds of T = 20 000 updates per MDP and point, at η = 1e-3 (the paper's)
# and 1e-2. Writes figures/sampled/stress.md (the tables crossnorm prints).
# Usage: experiments/sampled-stress.sh [OUT_DIR]   (default out/sampled-stress; about
# 20 min on two cores).
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-out/sampled-stress}
cargo build --release --quiet --features python
bin=target/release/crossnorm
mkdir -p figures/sampled
md=figures/sampled/stress.md
{
  echo "# stress --sampled (experiments/sampled-stress.sh)"
  echo
  echo "\`exact ok\`: MDPs most of whose seeds with the exact mean do not diverge;"
  echo "\`broken\`: of those, MDPs most of whose seeds with the minibatch's mean diverge"
  echo "(95 % Wilson interval); \`rescued\`: the other way round. The same minibatches for"
  echo "both. \`expected ok\`: MDPs whose expected update converges (rate < 0)."
} >"$md.tmp"
for eta in 0.001 0.01; do
  for b in 256 16; do
    dir="$out/eta$eta-b$b"
    cmd=(stress --family dense,star --states 7 --features 8 --count 500 --seed 1 --eta "$eta"
         --sampled batch --sampled-batch "$b" --sampled-seeds 4 --sampled-iters 20000 --out "$dir")
    {
      echo
      echo "## η = $eta, B = $b"
      echo
      echo "\`crossnorm ${cmd[*]}\`"
      echo
      echo '```'
      "$bin" "${cmd[@]}" 2>/dev/null
      echo '```'
    } >>"$md.tmp"
  done
done
mv "$md.tmp" "$md"
echo "$md updated from $out"
