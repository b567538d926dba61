#!/usr/bin/env bash
# Reproduces the paper's silo discharges (issue 7): fill + settle once (configs/fill.toml), then
# SOFT, HARD and ADHE from the same packing, then figures and docs/reproduction/report.md.
# Usage: scripts/reproduce_paper.sh [THREADS]   (env: BIN=build/granaria, RUNS=runs,
#        OUT=docs/reproduction, CASES="soft hard adhe", EXTRA_ADHE_NONADHESIVE_WALLS=1,
#        EXTRA_ADHE_NOPEELING=1)
# The two extras separate the mechanisms of the ADHE delay (issue 7): adhesion at the walls
# (ADHE with silo.surface_energy = 0) and the adhesive tangential law's peeling (ADHE with
# jkr + mindlin_noslip: JKR bonds kept, tangential force capped at mu (N + 2 Nc) from the
# first touch, no Savkoor-Briggs peeling stage).
# Existing finished runs (summary.json present) are reused, not recomputed.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-build/granaria}
RUNS=${RUNS:-runs}
OUT=${OUT:-docs/reproduction}
THREADS=${1:-1}
CASES=${CASES:-"soft hard adhe"}
PY=/usr/bin/python3
mkdir -p "$RUNS" "$OUT"

run_once() {  # name config [--set ...]
  local name=$1 cfg=$2; shift 2
  if [ -f "$RUNS/$name/summary.json" ]; then echo "reuse $RUNS/$name"; return; fi
  echo "run $name ($cfg) ..."
  "$BIN" run "$cfg" --out "$RUNS/$name" --threads "$THREADS" --force \
    --set particles.from_packing="$RUNS/fill/packing.h5" "$@" > "$RUNS/$name.log" 2>&1 || true
  grep -E '"(exit_reason|t_50|wall_s)"' "$RUNS/$name/summary.json" || true
}

if [ ! -f "$RUNS/fill/summary.json" ]; then
  echo "fill + settle ..."
  "$BIN" run configs/fill.toml --out "$RUNS/fill" --threads "$THREADS" --force > "$RUNS/fill.log" 2>&1
fi
for c in $CASES; do run_once "$c" "configs/$c.toml"; done
ARGS=()
for c in $CASES; do ARGS+=("$c=$RUNS/$c"); done
if [ "${EXTRA_ADHE_NONADHESIVE_WALLS:-0}" = 1 ]; then
  run_once adhe_nonadhesive_walls configs/adhe.toml --set silo.surface_energy=0.0
  ARGS+=("adhe_nonadhesive_walls=$RUNS/adhe_nonadhesive_walls")
fi
if [ "${EXTRA_ADHE_NOPEELING:-0}" = 1 ]; then
  run_once adhe_nopeeling configs/adhe.toml --set contact.tangential=mindlin_noslip
  ARGS+=("adhe_nopeeling=$RUNS/adhe_nopeeling")
fi
$PY scripts/silo_figures.py --out "$OUT" "${ARGS[@]}"
$PY scripts/silo_report.py --out "$OUT/report.md" --fill "$RUNS/fill" --figs "$OUT" "${ARGS[@]}"
