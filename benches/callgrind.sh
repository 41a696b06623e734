#!/usr/bin/env bash
# Instructions per RK4 step per trajectory, counted by callgrind (noise-free, repeatable).
# Two fixed runs (N1 and N2 steps; 8 trajectories for the batch kernels) are counted; the
# difference divided by trajectories x (N2 - N1) removes start-up (8 trajectories for the batch). The paper plan rests until
# 10 s and moves from 10 s to 30 s: steps 2000..6000 count the loop at rest (the reference
# held), steps 12000..16000 the loop in motion (the plan and (4.2) evaluated at every stage
# time). Valgrind has no AVX-512, so the 8-lane kernel is counted in its AVX2 build.
# Usage: bash benches/callgrind.sh (honours CARGO_TARGET_DIR).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --quiet --release --example paper_run
bin=${CARGO_TARGET_DIR:-target}/release/examples/paper_run
# The instructions of one run, nothing where the run under callgrind did not finish (valgrind's
# decoder lacks an instruction the build emits: the run dies on SIGILL, and what ran before it
# is no count of the run).
count() {
  local out rc=0
  out=$(mktemp)
  valgrind --tool=callgrind --callgrind-out-file="$out" "$bin" "$@" >/dev/null 2>&1 || rc=$?
  if [ "$rc" -eq 0 ]; then
    callgrind_annotate "$out" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1}'
  fi
  rm -f "$out"
}
# Instructions per step between the counts a (n1 steps) and b (n2 steps), or why there is none:
# the run (the arguments after the fifth, at n2 steps) failing on its own too, or valgrind alone.
per_step() {
  local a=$1 b=$2 div=$3 n1=$4 n2=$5
  shift 5
  if [ -n "$a" ] && [ -n "$b" ]; then
    echo $(( (b - a) / (div * (n2 - n1)) ))
  elif ! "$bin" "$@" >/dev/null 2>&1; then
    echo "run failed"
  else
    echo "n/a (valgrind cannot run it)"
  fi
}
echo "| controller | path | at rest (steps 2000-6000) | in motion (steps 12000-16000) |"
echo "|---|---|---:|---:|"
for kind in pbc flatness; do
  for mode in record scalar lanes4 lanes8; do
    per=8
    [ "$mode" = record ] && per=1
    row=""
    for window in "2000 6000" "12000 16000"; do
      read -r n1 n2 <<<"$window"
      a=$(count "$kind" "$n1" "$mode")
      b=$(count "$kind" "$n2" "$mode")
      row="$row | $(per_step "$a" "$b" "$per" "$n1" "$n2" "$kind" "$n2" "$mode")"
    done
    case $mode in
      record) label="simulate (1 trajectory, recorded every step)" ;;
      scalar) label="batch, scalar kernel (metrics only)" ;;
      lanes4) label="batch, 4-lane kernel (metrics only)" ;;
      lanes8) label="batch, 8-lane kernel (metrics only)" ;;
    esac
    echo "| $kind | $label$row |"
  done
done
# The sampled-data loop, one trajectory: 1 kHz and 100 Hz, noise on all eight channels, quantised
# positions, a one-period delay, input limits and a 20 ms lag (the law once per period), at rest
# and in motion (the paper plan rests until 10 s and moves from 10 s to 30 s).
echo
echo "| controller | sampled-data path (1 trajectory) | at rest (steps 2000-6000) | in motion (steps 12000-16000) |"
echo "|---|---|---:|---:|"
for kind in pbc flatness; do
  for mode in sampled sampled_metrics sampled100 sampled100_metrics; do
    row=""
    for window in "2000 6000" "12000 16000"; do
      read -r s1 s2 <<<"$window"
      a=$(count "$kind" "$s1" "$mode")
      b=$(count "$kind" "$s2" "$mode")
      row="$row | $(per_step "$a" "$b" 1 "$s1" "$s2" "$kind" "$s2" "$mode")"
    done
    case $mode in
      sampled) label="simulate, 1 kHz, noise, delay, limits, lag (recorded every step)" ;;
      sampled_metrics) label="1 kHz, noise, delay, limits, lag (metrics only, one Monte-Carlo sample)" ;;
      sampled100) label="simulate, 100 Hz, noise, delay, limits, lag (recorded every step)" ;;
      sampled100_metrics) label="100 Hz, noise, delay, limits, lag (metrics only, one Monte-Carlo sample)" ;;
    esac
    echo "| $kind | $label$row |"
  done
done
