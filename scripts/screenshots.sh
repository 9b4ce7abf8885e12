#!/usr/bin/env bash
# Renders the README's screenshots of every shading mode, cut, criterion and selection on the
# built-in synthetic tractogram (20 000 fibers at 0.5 mm, RAS+ mm within ±70, ±85, ±60), into
# docs/img/ (or $OUT_DIR). Runs anywhere `fiblet render` does (lavapipe included).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p fiblet-cli
fiblet=target/release/fiblet
out=${OUT_DIR:-docs/img}
mkdir -p "$out"
view=(--size 480x320 --azimuth 35 --elevation 15 --pipeline compute)
shot() { # name, options...
  local name=$1; shift
  "$fiblet" render -o "$out/$name.png" -f "${view[@]}" "$@"
}
shot orientation --shading orientation
shot illuminated --shading illuminated
shot illuminated-ssao-fxaa --shading illuminated --ssao --fxaa
shot endpoints --shading endpoints --lighting
shot fiber --shading fiber
shot solid --shading solid --lighting --ssao
shot colormap-length --shading colormap --colormap viridis --color-by length --lighting
shot depth-cue --shading illuminated --depth-cue --background 0.1,0.1,0.12
shot clip --shading illuminated --clip "x<0"
shot slab --shading illuminated --slab z,-8,8
shot cut-box --shading illuminated --cut-box -80,-90,0,0,0,70
# trimesh's unit sphere (tests/data/meshes) scaled to a 35 mm radius, moved 20 mm left.
sphere=$(mktemp --suffix .obj)
trap 'rm -f "$sphere"' EXIT
awk '/^v /{printf "v %f %f %f\n", $2 * 35 - 20, $3 * 35, $4 * 35; next} {print}' \
  tests/data/meshes/sphere.obj > "$sphere"
shot cut-mesh --shading illuminated --cut-mesh "$sphere"
shot cut-mesh-inside --shading illuminated --cut-mesh "$sphere:outside"
shot min-length --shading illuminated --min-length 120
shot near --shading colormap --color-by distance --near 30,20,10,15 --colormap magma --lighting
shot select --shading illuminated --select 0-40 --highlight --x-ray
echo "wrote $out"
