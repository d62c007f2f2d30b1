#!/usr/bin/env bash
# Renders every SVG under a directory (default results/plots) to PNG in a real
# browser, headless Chromium (Debian's package: apt-get install chromium), to
# check that the pictures display. PNGs go to OUT (default /tmp/quadtune-png).
set -euo pipefail
dir=${1:-results/plots}
out=${2:-/tmp/quadtune-png}
command -v chromium >/dev/null || { echo "render-plots: needs chromium (apt-get install chromium)" >&2; exit 2; }
mkdir -p "$out"
profile=$(mktemp -d)
trap 'rm -rf "$profile"' EXIT
for svg in "$dir"/*.svg; do
  png="$out/$(basename "${svg%.svg}").png"
  chromium --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
    --disable-background-networking --disable-component-update --disable-sync \
    --user-data-dir="$profile" --hide-scrollbars --window-size=800,480 \
    --screenshot="$png" "file://$(readlink -f "$svg")" >/dev/null 2>&1
  [ -s "$png" ] || { echo "render-plots: $svg did not render" >&2; exit 1; }
  echo "$png"
done
