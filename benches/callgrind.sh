#!/usr/bin/env bash
# Instructions per RK4 step per trajectory, counted by callgrind (noise-free, repeatable).
# Two fixed runs (N1 and N2 steps; 4 trajectories for the batch kernels) are counted; the
# difference divided by trajectories x (N2 - N1) removes start-up. Usage: bash benches/callgrind.sh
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
echo "| controller | path | instructions per RK4 step per trajectory |"
echo "|---|---|---:|"
for kind in pbc flatness; do
  for mode in record scalar lanes; do
    a=$(count "$kind" "$n1" "$mode")
    b=$(count "$kind" "$n2" "$mode")
    per=4
    [ "$mode" = record ] && per=1
    case $mode in
      record) label="simulate (1 trajectory, recorded every step)" ;;
      scalar) label="batch, scalar kernel (metrics only)" ;;
      lanes) label="batch, SIMD lanes kernel (metrics only)" ;;
    esac
    echo "| $kind | $label | $(( (b - a) / (per * (n2 - n1)) )) |"
  done
done
for kind in pbc flatness; do
  for mode in sampled sampled_metrics; do
    a=$(count "$kind" "$n1" "$mode")
    b=$(count "$kind" "$n2" "$mode")
    case $mode in
      sampled) label="simulate, sampled 1 kHz, noise, delay, limits, lag (recorded every step)" ;;
      sampled_metrics) label="sampled 1 kHz, noise, delay, limits, lag (one sample, metrics only)" ;;
    esac
    echo "| $kind | $label | $(( (b - a) / (n2 - n1) )) |"
  done
done
