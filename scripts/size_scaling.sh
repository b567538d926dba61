#!/usr/bin/env bash
# Cost per particle-step and peak memory against particle count (issue 6). Printed, not asserted.
# Usage: [SCENE=gas|bed] scripts/size_scaling.sh [THREADS] [STEPS] [N ...]
#   (default gas 1 400 5000 50000 500000; bed 1 400 5000 45000 500000)
# SCENE=gas (default): a 3D cube of equal HARD spheres (0.6 mm) on grid sites 1.02 diameters
#   apart, random velocities of 0.5 m/s, no gravity, Hertz + Mindlin-Deresiewicz, 0.2 dt_R; the
#   same density at every N. Its contacts are collisions, and change with time (195, 266, 309, 225
#   among 5,000 spheres at steps 200, 400, 800, 1,600).
# SCENE=bed: the settled 3D bed of configs/bed3d_settle.toml (5,000 spheres, 1.9 pair contacts
#   each, packing configs/packings/bed3d_5000.h5) repeated K x K times, each copy in its own box
#   (scripts/tile_packing.py), N = 5000 K^2; every copy evolves as the original does, so the
#   contacts per particle are the same at every N. Needs python3-h5py (scripts/setup.sh).
# Each N runs for S and for 2 S steps from the same start, the same physical times at every N;
# "steady" is the extra S steps, (wall(2 S) - wall(S)) / (S N), in which the set-up
# (filling, the first list build, the first touch of the buffers) cancels; the median of
# REPEAT = max(1, 50,000 / N) pairs. "whole" is wall(2 S) / (2 S N), set-up included. The peak
# RSS is the longer run's.
# ROUNDS=R (default 1) runs the list of sizes R times, interleaved; it then prints, per round
# and as the median, each size's steady cost over the mean of the smallest size's rows in the
# same round (with 5000 500000 5000: the large store beside the small one before and after it).
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS=${1:-1}
STEPS=${2:-400}
shift $(( $# > 2 ? 2 : $# )) || true
SIZES=("$@")
SCENE=${SCENE:-gas}
case $SCENE in
  gas) [ ${#SIZES[@]} -gt 0 ] || SIZES=(5000 50000 500000) ;;
  bed) [ ${#SIZES[@]} -gt 0 ] || SIZES=(5000 45000 500000) ;;
  *) echo "size_scaling: SCENE must be gas or bed, not '$SCENE'" >&2; exit 2 ;;
esac
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
ROUNDS=${ROUNDS:-1}
[[ $ROUNDS =~ ^[1-9][0-9]*$ ]] || { echo "size_scaling: ROUNDS must be a positive integer, not '$ROUNDS'" >&2; exit 2; }
printf '%-9s %8s %8s %14s %14s %12s %12s %6s\n' particles threads steps 'whole ns/p-s' 'steady ns/p-s' peak_RSS_MB KB/particle round
: > "$tmp/rows"
for round in $(seq "$ROUNDS"); do
for n in "${SIZES[@]}"; do
  if [ "$SCENE" = bed ]; then
    K=$(/usr/bin/python3 -c "import math;k=math.isqrt($n//5000);print(k if 5000*k*k==$n else 0)")
    [ "$K" -gt 0 ] || { echo "size_scaling: with SCENE=bed, N must be 5000 K^2 (5000, 20000, 45000, ...), not $n" >&2; exit 2; }
    /usr/bin/python3 scripts/tile_packing.py configs/bed3d_settle.toml configs/packings/bed3d_5000.h5 "$K" "$tmp/bed$n" > /dev/null
  fi
  [ "$SCENE" = bed ] || side=$(/usr/bin/python3 -c "import math;print(math.ceil($n ** (1/3)) * 0.612e-3)")
  s1=$STEPS
  reps=$(( n < 50000 ? 50000 / n : 1 ))
  rm -f "$tmp/wall$n"
  for rep in $(seq "$reps"); do
  for steps in $s1 $(( 2 * s1 )); do
    if [ "$SCENE" = bed ]; then
      cfg=$tmp/bed$n/config.toml
    else
      cfg=$tmp/c$n.toml
      cat > "$tmp/c$n.toml" <<TOML
[run]
dimension = 3
steps = $steps
progress_interval_s = 1000.0
[time]
dt_fraction = 0.2
[physics]
gravity = [0.0, 0.0, 0.0]
[domain]
lo = [-0.002, -0.002, -0.002]
hi = [$(/usr/bin/python3 -c "print($side + 0.002)"), $(/usr/bin/python3 -c "print($side + 0.002)"), $(/usr/bin/python3 -c "print($side + 0.002)")]
[contact]
normal = "hertz"
tangential = "mindlin_deresiewicz"
[[materials]]
name = "hard"
density = 2650.0
youngs_modulus = 7.0e10
poisson_ratio = 0.25
friction = 0.35
[particles.fill]
material = "hard"
seed = 1
region_lo = [0.0, 0.0, 0.0]
region_hi = [$side, $side, $side]
velocity_jitter = 0.5
classes = [ { diameter = 0.6e-3, count = $n } ]
TOML
    fi
    rm -rf "$tmp/r$n"
    /usr/bin/time -f "%M" -o "$tmp/rss$n" build/granaria run "$cfg" --steps "$steps" --threads "$THREADS" \
        --out "$tmp/r$n" > "$tmp/log$n" 2>&1 || { echo "N = $n failed:"; tail -3 "$tmp/log$n"; exit 1; }
    /usr/bin/python3 -c "import json;print(json.load(open('$tmp/r$n/summary.json'))['wall_s'])" >> "$tmp/wall$n"
  done
  done
  /usr/bin/python3 - "$n" "$THREADS" "$s1" "$(cat "$tmp/rss$n")" "$round" "$tmp/rows" $(cat "$tmp/wall$n") <<'PY'
import statistics, sys
n, th, s1, rss, rnd = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4]), int(sys.argv[5])
w = [float(x) for x in sys.argv[7:]]
w1, w2 = w[0::2], w[1::2]
whole = statistics.median(w2) / (2 * s1 * n)
steady = statistics.median(b - a for a, b in zip(w1, w2)) / (s1 * n)
print('%-9d %8d %8d %14.1f %14.1f %12.1f %12.3f %6d' % (n, th, 2 * s1, 1e9 * whole, 1e9 * steady,
      rss / 1024, rss / n, rnd))
open(sys.argv[6], 'a').write('%d %d %.6g\n' % (rnd, n, 1e9 * steady))
PY
done
done
/usr/bin/python3 - "$tmp/rows" <<'PY'
import statistics, sys
rows = [l.split() for l in open(sys.argv[1])]
rows = [(int(r), int(n), float(c)) for r, n, c in rows]
small = min(n for _, n, _ in rows)
sizes = sorted({n for _, n, _ in rows if n != small})
if not sizes:
    sys.exit(0)
print('steady cost over the mean of the %d-sphere rows of the same round:' % small)
for n in sizes:
    per = []
    for r in sorted({r for r, _, _ in rows}):
        base = [c for q, m, c in rows if q == r and m == small]
        per += [c / statistics.mean(base) for q, m, c in rows if q == r and m == n]
    print('  %d: %s  (median %.3f)' % (n, ' / '.join('%.3f' % x for x in per), statistics.median(per)))
PY
