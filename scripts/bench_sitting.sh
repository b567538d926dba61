#!/bin/bash
# One benchmark sitting (docs/performance.md): Granaria with the neighbour list and with the
# cell scan (skin 0), and LAMMPS beside it, interleaved, 2 rounds. Outputs in /tmp/sit_*.
cd "$(dirname "$0")/.."
set -u
for r in 1 2; do
  for th in 1 2; do
    build/granaria bench --scene hard-noslip,hard,adhe --threads $th --steps 4000 --repeat 3 --json /tmp/sit_g_${r}_${th}.json > /tmp/sit_g_${r}_${th}.txt 2>&1
    build/granaria bench --scene hard-noslip,hard,adhe --threads $th --steps 4000 --repeat 3 --set contact.neighbour_skin_fraction=0 > /tmp/sit_g0_${r}_${th}.txt 2>&1
    for sc in hard adhe; do bash ../shared/peers/lammps-bench/bench_lammps.sh $th 4000 3 $sc > /tmp/sit_l_${r}_${th}_${sc}.txt 2>&1; done
  done
done
echo done
