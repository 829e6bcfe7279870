#!/usr/bin/env bash
# Makes the README gallery: one still per figure, 480 pixels wide, from the shots of
# `tide reproduce all --quality final` (or any folder of shots named after their presets).
#   tools/gallery.sh [SHOTS_DIR]      default shots/reproduce/final; writes docs/gallery/*.png
set -euo pipefail
cd "$(dirname "$0")/.."
shots=${1:-shots/reproduce/final}
out=docs/gallery
mkdir -p "$out"
# figure id, preset, frame: a frame that shows the figure's motion.
while read -r figure preset frame; do
  src=$(printf "%s/%s/render/frame_%04d.png" "$shots" "$preset" "$frame")
  if [ ! -f "$src" ]; then echo "gallery: $src missing; skipped" >&2; continue; fi
  ffmpeg -nostdin -loglevel error -y -i "$src" -vf "scale=480:-2:flags=area" "$out/$figure.png"
  echo "gallery: $out/$figure.png from $src"
done <<'LIST'
genevaux2003-fig1 ball_in_tank_final 14
genevaux2003-fig2 dam_break 14
genevaux2003-fig7 buoyancy 16
genevaux2003-fig8 ricochet 18
genevaux2003-fig9 jet_cube 30
genevaux2003-fig10 jet_cube_solid_only 30
genevaux2003-fig11 u_tube 19
maoyang2006-fig6 two_blobs 4
maoyang2006-fig7 crossing_bars 5
maoyang2006-fig8 ball_through_disk 5
maoyang2006-fig9a egg_floor 30
maoyang2006-fig9c egg_funnel 33
kim2000-viscous-drip viscous_drip_final 61
kim2000-honey-on-a-slope honey_on_slope 60
kim2000-stickiness sticky_ceiling 40
LIST
