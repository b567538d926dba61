#!/usr/bin/env bash
# Cost per particle-step and peak memory against particle count (issue 6): a 3D cube of equal
# HARD spheres (0.6 mm) on grid sites 1.02 diameters apart, random velocities of 0.5 m/s, no
# gravity, Hertz + Mindlin-Deresiewicz, 0.2 dt_R; the same density at every N. Printed, not
# asserted. Usage: scripts/size_scaling.sh [THREADS] [STEPS] [N ...]  (default 1 400 5000 50000 500000)
set -euo pipefail
cd "$(dirname "$0")/.."
THREADS=${1:-1}
STEPS=${2:-400}
shift $(( $# > 2 ? 2 : $# )) || true
SIZES=("$@")
[ ${#SIZES[@]} -gt 0 ] || SIZES=(5000 50000 500000)
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
printf '%-9s %8s %14s %10s %12s %12s\n' particles threads p-steps/s ns/p-step peak_RSS_MB KB/particle
for n in "${SIZES[@]}"; do
  side=$(/usr/bin/python3 -c "import math;print(math.ceil($n ** (1/3)) * 0.612e-3)")
  cat > "$tmp/c$n.toml" <<TOML
[run]
dimension = 3
steps = $STEPS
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
  /usr/bin/time -f "%M" -o "$tmp/rss$n" build/granaria run "$tmp/c$n.toml" --threads "$THREADS" \
      --out "$tmp/r$n" > "$tmp/log$n" 2>&1 || { echo "N = $n failed:"; tail -3 "$tmp/log$n"; exit 1; }
  rate=$(/usr/bin/python3 -c "import json;print(json.load(open('$tmp/r$n/summary.json'))['particle_steps_per_s'])")
  rss=$(cat "$tmp/rss$n")
  /usr/bin/python3 -c "print('%-9d %8d %14.4g %10.1f %12.1f %12.3f' % ($n, $THREADS, $rate, 1e9/$rate, $rss/1024, $rss/$n))"
done
