#!/usr/bin/env bash
# Compiles every shaders/<pass>.<stage>.glsl to shaders/spv/<pass>.<stage>.spv (plus the variants
# listed below) with glslangValidator. The SPIR-V is committed; `cargo test -p fiblet-gpu`
# recompiles into a temporary folder and fails when the committed files are stale.
# Usage: shaders/build.sh [OUT_DIR]   (default: shaders/spv)
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${1:-$here/spv}"
mkdir -p "$out"
command -v glslangValidator >/dev/null || { echo "glslangValidator not found: install glslang-tools" >&2; exit 3; }

compile() { # source, output name, extra flags...
  local src="$1" name="$2"; shift 2
  local stage
  stage="$(basename "$src" .glsl)"; stage="${stage##*.}"
  local log
  if ! log="$(glslangValidator --target-env vulkan1.3 -S "$stage" -I"$here" "$@" -o "$out/$name.spv" "$here/$src" 2>&1)"; then
    echo "$log" >&2
    exit 1
  fi
}

for src in "$here"/*.*.glsl; do
  base="$(basename "$src" .glsl)"
  compile "$(basename "$src")" "$base"
done
# Variants: the G-buffer fragment shader fed by mesh per-primitive outputs, and the
# single-thread decoder.
compile gbuffer.frag.glsl gbuffer_perprim.frag -DPER_PRIMITIVE
compile fiblet.mesh.glsl fiblet_serial.mesh -DSERIAL
