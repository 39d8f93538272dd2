#!/bin/sh
# Run one issgeo fuzz target (see docs/fuzzing.md).
#   fuzz/run.sh TARGET [SECONDS] [extra libFuzzer flags...]
# New corpus entries go to a scratch directory (the first corpus dir), so the
# committed seeds in fuzz/corpus/TARGET stay small; fuzz/regressions is
# replayed by every target; crashes go to
# fuzz/artifacts/TARGET/. The instrumented build uses its own target dir
# (default /work/target-fuzz): it never shares the engine's build.
set -eu
target=$1
seconds=${2:-600}
[ $# -ge 2 ] && shift 2 || shift 1
here=$(cd "$(dirname "$0")" && pwd)
case $target in
  tle) max_len=4096 ;;
  omm | points | ffi) max_len=8192 ;;
  config | exif | photo) max_len=16384 ;;
  *) echo "unknown target $target (tle omm points config exif photo ffi)" >&2; exit 2 ;;
esac
scratch=${FUZZ_SCRATCH:-/tmp/issgeo-fuzz-corpus}/$target
mkdir -p "$scratch"
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-/work/target-fuzz}
# One worker thread for rayon: libFuzzer runs one input at a time.
export RAYON_NUM_THREADS=${RAYON_NUM_THREADS:-1}
cd "$here"
# -a: debug assertions (integer overflow checks) in the whole build.
exec nice -n "${NICE:-10}" cargo +nightly fuzz run -a "$target" "$scratch" "corpus/$target" regressions -- \
  -max_total_time="$seconds" -rss_limit_mb=4096 -max_len="$max_len" -timeout=30 \
  -print_final_stats=1 "$@"
