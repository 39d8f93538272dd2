#!/bin/sh
# The blind-pointing measurement of docs/blind_accuracy.md (issue 13):
# hard synthetic scenes with the default exp.toml (mission + TLE only, the
# bundled 4096x2048 reference), the orient stage on every scene, the blind
# solver's hypotheses on every frame, and the pointing errors against the
# truth.
#
#   scripts/blind_accuracy.sh OUT [SCENES [SEED]]
#
# Environment: ISSGEO (the binary, default target/release/issgeo),
# ISSGEO_SHARED_DATA (the shared data set: regional crops, the 16384x8192
# global texture and the TLE history the scenes are drawn from).
# Writes OUT/scene_*/{orient,blind}/, OUT/eval_orient.txt (the orient stage
# against the truth, `issgeo eval --pointing-from orient`) and
# OUT/frames.tsv + OUT/summary.txt (scripts/blind_accuracy.py).
set -eu
OUT=$1
N=${2:-30}
SEED=${3:-13}
BIN=${ISSGEO:-target/release/issgeo}
HERE=$(dirname "$0")
[ -d "$OUT" ] || nice -n 10 "$BIN" synth "$OUT" --scenes "$N" --seed "$SEED"
for d in "$OUT"/scene_*; do
  t0=$(date +%s)
  nice -n 10 "$BIN" orient "$d" > "$d/orient.log" 2>&1 || true
  echo "$(basename "$d") orient $(( $(date +%s) - t0 )) s" >&2
  for p in "$d"/raw/*.JPG; do
    id=$(basename "$p" .JPG)
    nice -n 10 "$BIN" solve --photo "$p" --tle "$d/iss.tle" --out "$d/blind/$id" \
      > "$d/blind_$id.log" 2>&1 || true
  done
done
"$BIN" eval --pointing-from orient "$OUT"/scene_* > "$OUT/eval_orient.txt" || true
python3 "$HERE/blind_accuracy.py" "$OUT"
