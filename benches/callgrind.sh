#!/usr/bin/env bash
# Instructions per RK4 step per trajectory, counted by callgrind (noise-free, repeatable).
# Two fixed runs of 4 trajectories (N1 and N2 steps) are counted; the difference divided by
# 4 (N2 - N1) removes start-up. Usage: bash benches/callgrind.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --quiet --release --example paper_run
bin=target/release/examples/paper_run
n1=2000
n2=6000
count() {
  local out
  out=$(mktemp)
  valgrind --tool=callgrind --callgrind-out-file="$out" "$bin" "$@" >/dev/null 2>&1
  callgrind_annotate "$out" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1}'
  rm -f "$out"
}
echo "| controller | kernel | instructions per RK4 step per trajectory |"
echo "|---|---|---:|"
for kind in pbc flatness; do
  for kernel in scalar lanes; do
    a=$(count "$kind" "$n1" "$kernel")
    b=$(count "$kind" "$n2" "$kernel")
    echo "| $kind | $kernel | $(( (b - a) / (4 * (n2 - n1)) )) |"
  done
done
