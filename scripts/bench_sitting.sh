#!/bin/bash
# One benchmark sitting (docs/performance.md): Granaria, a second Granaria column and LAMMPS
# beside them, interleaved, ROUNDS rounds (default 2). The second column is the same binary
# with skin 0 (the neighbour list rebuilt every step), or the binary in COMPARE_BIN (e.g. an
# earlier commit's build).
# Outputs in /tmp/sit_*: g = build/granaria, g0 = the second column, l = LAMMPS.
cd "$(dirname "$0")/.."
set -u
ROUNDS=${ROUNDS:-2}
# The two Granaria columns alternate which runs first (round 1: build/granaria first).
for r in $(seq 1 "$ROUNDS"); do
  for th in 1 2; do
    main() { build/granaria bench --scene hard-noslip,hard,adhe --threads $th --steps 4000 --repeat 3 --json /tmp/sit_g_${r}_${th}.json > /tmp/sit_g_${r}_${th}.txt 2>&1; }
    second() {
      if [ -n "${COMPARE_BIN:-}" ]; then
        "$COMPARE_BIN" bench --scene hard-noslip,hard,adhe --threads $th --steps 4000 --repeat 3 > /tmp/sit_g0_${r}_${th}.txt 2>&1
      else
        build/granaria bench --scene hard-noslip,hard,adhe --threads $th --steps 4000 --repeat 3 --set contact.neighbour_skin_fraction=0 > /tmp/sit_g0_${r}_${th}.txt 2>&1
      fi
    }
    if [ $((r % 2)) = 1 ]; then main; second; else second; main; fi
    for sc in hard adhe; do bash ../shared/peers/lammps-bench/bench_lammps.sh $th 4000 3 $sc > /tmp/sit_l_${r}_${th}_${sc}.txt 2>&1; done
  done
done
echo done
