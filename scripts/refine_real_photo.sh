#!/usr/bin/env bash
# The VIIRS refinement (paper §2.8) on the real photo ISS029-E-28787 from the
# shared data set: first georeferencing (orient, simulate, match, georef, as
# tests/pipeline.rs does), then `issgeo refine`, once against the bundled
# 4096×2048 Black Marble texture and once against the shared 16384×8192 one.
# Prints the log-luminance NCC against the reference before and after the
# second georeferencing; the before | after overlays are geo2/<id>_overlay.png.
#
# Usage: scripts/refine_real_photo.sh [OUT_DIR]   (needs ../shared/data and a
# release build: cargo build --release -p issgeo --bin issgeo)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
shared=${ISSGEO_SHARED_DATA:-$root/../shared/data}
bin=${CARGO_TARGET_DIR:-$root/target}/release/issgeo
out=${1:-$(mktemp -d)}
photo=$shared/iss/eol_small_night_sprites_lightning/ISS029-E-28787.JPG
tle=$shared/tle/iss_25544_quoted_near_photo_dates.tle
hires=$shared/textures/BlackMarble_VIIRS_gibs_platecarree_16384x8192.jpg
for f in "$photo" "$tle" "$bin"; do
    [ -e "$f" ] || { echo "missing: $f" >&2; exit 2; }
done
exp=$out/exp
mkdir -p "$exp/raw"
cp "$photo" "$exp/raw/"
cat > "$exp/exp.toml" <<TOML
[experiment]
mission = "ISS029"

[orbit]
tle = ["$tle"]

[search]
yaw = { min_deg = -90.0, max_deg = 10.0, step_deg = 10.0 }
pitch = { min_deg = 40.0, max_deg = 75.0, step_deg = 5.0 }
roll = { min_deg = -10.0, max_deg = 10.0, step_deg = 5.0 }

[matcher]
long_side = 640

[refine]
render_long_side = 640
outlier_px = 4.0
TOML
for stage in orient simulate match georef; do
    "$bin" "$stage" "$exp"
done
cp -r "$exp" "$out/exp_hires"
printf '\n[viirs]\nreference = "%s"\n' "$hires" >> "$out/exp_hires/exp.toml"
for e in "$exp" "$out/exp_hires"; do
    "$bin" refine "$e" --force
done
echo "overlays: $exp/geo2/ISS029-E-28787_overlay.png $out/exp_hires/geo2/ISS029-E-28787_overlay.png"
