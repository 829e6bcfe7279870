#!/usr/bin/env bash
# Sets tide up on Debian 12 in one step: installs the missing Debian packages, configures and
# builds (Release, Ninja, ccache when present, -j2), then either renders the default preset
# or runs the whole test suite.
#
#   tools/setup.sh render [PRESET]   build the driver and the stages, then `tide run PRESET`
#                                    (default: ball_in_tank)
#   tools/setup.sh test              build everything, then run every test (ctest)
#   tools/setup.sh build             install and build everything only
#
# Environment: BUILD_DIR (default build), JOBS (default 2), CMAKE_ARGS (extra -D options),
# CXX (the compiler of a new build folder, e.g. clang++ for -DTIDE_FUZZ=ON), CTEST_EXCLUDE
# (a regular expression of tests `test` leaves out).
set -euo pipefail
cd "$(dirname "$0")/.."

mode=${1:-render}
preset=${2:-ball_in_tank}
build_dir=${BUILD_DIR:-build}
jobs=${JOBS:-2}

# Exactly what the build, the tests and the movie encoding need.
packages=(
  g++ cmake ninja-build pkg-config
  libeigen3-dev libtbb-dev nlohmann-json3-dev libcli11-dev libspdlog-dev libfmt-dev
  libpng-dev libassimp-dev libosmesa6-dev libembree-dev libcgal-dev libopenvdb-dev libboost-iostreams-dev
  libgtest-dev libgmock-dev
  ffmpeg
)
# The farm tests start a private Slurm on this host; the report test loads a report in
# headless Chromium; the Blender import script is run in Blender, whose glTF add-on and the
# animation sampler need NumPy (not a dependency of Debian's blender package).
if [ "$mode" = test ]; then
  packages+=(slurm-wlm slurmctld slurmd slurm-client munge chromium blender python3-numpy)
fi
# Fuzzing and the sanitizers with clang: libFuzzer and the sanitizer runtimes.
case "${CMAKE_ARGS:-}" in *TIDE_FUZZ=ON*) packages+=(clang libclang-rt-14-dev) ;; esac

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
else
  echo "setup: all ${#packages[@]} packages present"
fi

# ccache (when installed) then shares compiled objects between checkouts in other folders.
export CCACHE_BASEDIR="$PWD"
# shellcheck disable=SC2086
cmake -S . -B "$build_dir" -G Ninja -DCMAKE_BUILD_TYPE=Release ${CMAKE_ARGS:-}
# A shot needs the driver and the stage executables only; the tests are built for `test`.
targets=()
[ "$mode" = render ] && targets=(--target tide tide-sim tide-surface tide-render)
cmake --build "$build_dir" -j "$jobs" "${targets[@]}"

case "$mode" in
  build) ;;
  render)
    "$build_dir/pipelines/tide" run "$preset"
    echo "setup: movie shots/$preset/$preset.mp4, contact sheet shots/$preset/${preset}_sheet.png;" \
      "open the report with: $build_dir/pipelines/tide report shots/$preset && xdg-open shots/$preset/report.html"
    ;;
  test)
    ctest --test-dir "$build_dir" --output-on-failure -j "$jobs" ${CTEST_EXCLUDE:+-E "$CTEST_EXCLUDE"}
    ;;
  *)
    echo "usage: tools/setup.sh [render [PRESET] | test | build]" >&2
    exit 2
    ;;
esac
