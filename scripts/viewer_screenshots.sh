#!/usr/bin/env bash
# Remakes README's screenshots of the desktop viewer (docs/img/viewer-*.png): the real window
# under Xvfb on lavapipe, grabbed with xwd (the X server's own dump, panels included) once each
# run has drawn its first frame. Needs xvfb and x11-apps (.ci/install-system.sh installs them).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p fiblet-cli
fiblet=$PWD/target/release/fiblet
out=docs/img
tmp=$(mktemp -d)
trap 'kill $xvfb 2>/dev/null || true; rm -rf "$tmp"' EXIT
display=:77
Xvfb $display -screen 0 1400x900x24 -nolisten tcp >/dev/null 2>&1 &
xvfb=$!
sleep 1
export DISPLAY=$display
"$fiblet" synth -o "$tmp/demo.fiblet" --fibers 20000 --quiet
"$fiblet" synth -o "$tmp/few.fiblet" --fibers 2500 --seed 3 --quiet
"$fiblet" synth -o "$tmp/second.tck" --fibers 1500 --preset sdstream --seed 7 --quiet

shot() { # name, then view's arguments: waits for the first frame, grabs the window
  local name=$1; shift
  rm -f "$tmp/cam.json"
  "$fiblet" view "$@" --size 1400x900 --save-camera "$tmp/cam.json" &
  local pid=$!
  for _ in $(seq 1 600); do [ -f "$tmp/cam.json" ] && break; sleep 0.5; done
  sleep 2
  xwd -silent -name fiblet > "$tmp/$name.xwd"
  kill $pid; wait $pid 2>/dev/null || true
  python3 scripts/xwd_to_png.py "$tmp/$name.xwd" "$out/viewer-$name.png"
  echo "$out/viewer-$name.png"
}

shot panels "$tmp/demo.fiblet" --azimuth 35 --elevation 15
shot illuminated "$tmp/demo.fiblet" --azimuth 35 --elevation 15 --shading illuminated --ssao --fxaa --clip 'y<10' \
  --min-length 40
shot two-tractograms "$tmp/few.fiblet" "$tmp/second.tck" --azimuth 120 --elevation 20 --shading illuminated
shot selection "$tmp/demo.fiblet" --azimuth 35 --elevation 15 --select 3000-3400 --highlight --depth-cue
