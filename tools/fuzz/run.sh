#!/usr/bin/env bash
# Runs every fuzz target for a bounded time and fails on any crash, hang, out-of-memory,
# leak or sanitizer report, keeping the input that caused it in BUILD/fuzz/artifacts/.
#
#   tools/fuzz/run.sh [BUILD_DIR] [SECONDS]   (defaults: build-fuzz, 60 seconds per target)
#
# BUILD_DIR is a clang build with -DTIDE_FUZZ=ON. The corpora start from the presets, the
# test scenes, a two-frame shot made by that build (its particle cache, mesh and manifest),
# and every input a fuzzer ever crashed on (tests/data/fuzz/<target>/, which the regression
# tests replay). Copy a new crash there once it is fixed.
set -euo pipefail
cd "$(dirname "$0")/../.."

# Mesa's one-time allocations, as in the test suite (the shot below renders with OSMesa).
export LSAN_OPTIONS="suppressions=$PWD/tools/lsan.supp${LSAN_OPTIONS:+:$LSAN_OPTIONS}"

build=${1:-build-fuzz}
seconds=${2:-60}
work="$build/fuzz"
rm -rf "$work/corpus" "$work/shot"
mkdir -p "$work"/corpus/{scene,ply,manifest} "$work/artifacts"

find scenes tests/data -name '*.json' -not -path '*/fuzz/*' | while read -r f; do
  cp "$f" "$work/corpus/scene/$(echo "$f" | tr '/' '_')"
done
"$build/pipelines/tide" run tests/data/tiny.json --out "$work/shot" --frames 1-2 -q
cp "$work/shot/sim/particles_0001.ply" "$work/corpus/ply/particles.ply"
cp "$work/shot/surface/liquid_0001.ply" "$work/corpus/ply/mesh.ply"
cp "$work/shot/manifest.json" "$work/corpus/manifest/manifest.json"
for t in scene ply manifest; do
  if [ -d "tests/data/fuzz/$t" ]; then cp tests/data/fuzz/"$t"/* "$work/corpus/$t/" 2>/dev/null || true; fi
done

status=0
for t in scene ply manifest; do
  echo "fuzz: $t for ${seconds}s"
  if ! "$build/tools/fuzz/fuzz_$t" -max_total_time="$seconds" -timeout=25 -rss_limit_mb=4096 \
      -artifact_prefix="$work/artifacts/$t-" -print_final_stats=1 "$work/corpus/$t" \
      > "$work/$t.log" 2>&1; then
    echo "fuzz: $t FAILED; the input is in $work/artifacts/, the report in $work/$t.log" >&2
    grep -E "ERROR|SUMMARY|==[0-9]+==|terminate called|what\(\)" "$work/$t.log" | head -20 >&2
    status=1
  else
    grep -E "stat::number_of_executed_units|cov:" "$work/$t.log" | tail -2
  fi
done
exit $status
