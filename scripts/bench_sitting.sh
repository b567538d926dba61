#!/bin/bash
# One benchmark sitting (docs/performance.md): Granaria, a second Granaria column and LAMMPS
# beside them, interleaved, ROUNDS rounds (default 2). The second column is the same binary
# with skin 0 (the neighbour list rebuilt every step), or the binary in COMPARE_BIN (e.g. an
# earlier commit's build). Each Granaria call measures 1 and 2 threads in 3 rounds of its own
# (granaria bench alternates them), so its speed-up compares rates taken seconds apart. The
# main column adds --cpu-capacity: one thread pinned to each CPU in the same rounds, so that
# the 2-thread rate is also measured against the two CPUs' summed speeds (docs/cli.md).
# Outputs in /tmp/sit_*: g = build/granaria, g0 = the second column, l = LAMMPS; then the table
# (scripts/sitting_table.py).
cd "$(dirname "$0")/.."
set -u
ROUNDS=${ROUNDS:-2}
rm -f /tmp/sit_g_* /tmp/sit_g0_* /tmp/sit_l_*
bench() { local bin=$1; shift; "$bin" bench --scene hard-noslip,hard,adhe --threads 1,2 --steps 4000 --repeat 3 "$@"; }
# The two Granaria columns alternate which runs first (round 1: build/granaria first).
for r in $(seq 1 "$ROUNDS"); do
  main() { bench build/granaria --cpu-capacity --json /tmp/sit_g_${r}.json > /tmp/sit_g_${r}.txt 2>&1; }
  second() {
    if [ -n "${COMPARE_BIN:-}" ]; then
      bench "$COMPARE_BIN" > /tmp/sit_g0_${r}.txt 2>&1
    else
      bench build/granaria --set contact.neighbour_skin_fraction=0 > /tmp/sit_g0_${r}.txt 2>&1
    fi
  }
  if [ $((r % 2)) = 1 ]; then main; second; else second; main; fi
  for th in 1 2; do
    for sc in hard adhe; do bash ../shared/peers/lammps-bench/bench_lammps.sh $th 4000 3 $sc > /tmp/sit_l_${r}_${th}_${sc}.txt 2>&1; done
  done
done
python3 scripts/sitting_table.py "$ROUNDS"
