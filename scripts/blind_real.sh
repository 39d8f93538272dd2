#!/usr/bin/env bash
# The real-photo table of docs/blind_real.md: `issgeo run` with a default
# exp.toml (mission + the TLE folder, max_gap_days = 4; EXTRA appends lines,
# e.g. a [paths] texture) on each city-light photo of ../shared/data/iss.
# Usage: scripts/blind_real.sh OUT [PHOTO_ID…]   (ISSGEO = the binary to run)
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
B=${ISSGEO:-$here/target/release/issgeo}
DATA=${ISSGEO_SHARED_DATA:-$here/../shared/data}
OUT=${1:?usage: $0 OUT [PHOTO_ID…]}
shift
LIST=${*:-ISS029-E-28787 ISS030-E-188140 ISS030-E-184140 ISS053-E-13244 ISS059-E-60484 ISS059-E-60517 ISS066-E-24523 ISS066-E-24524 ISS067-E-364481 ISS068-E-1000 ISS071-E-170351}
mkdir -p "$OUT"
for n in $LIST; do
  p=$(ls "$DATA"/iss/*/"$n".JPG)
  d=$OUT/$n
  mkdir -p "$d/raw"
  cp -n "$p" "$d/raw/"
  printf '[experiment]\nmission = "%s"\n\n[orbit]\ntle = ["%s"]\nmax_gap_days = 4\n%s' \
    "${n%%-*}" "$DATA/tle" "${EXTRA:-}" > "$d/exp.toml"
  rc=0
  "$B" run "$d" > "$d/run.log" 2>&1 || rc=$?
  echo "$n exit=$rc $(grep -E "^$n " "$d/run.log" | tail -1 | tr -s ' ' | cut -c1-200)" | tee -a "$OUT/summary.txt"
done
