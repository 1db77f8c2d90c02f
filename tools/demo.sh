#!/usr/bin/env bash
# `make demo`: runs the most complete end-to-end piece the project has today and says what it ran.
set -euo pipefail
build=${1:-build}
out=${SPLAM_DEMO_OUT:-$build/demo}
mkdir -p "$out"
if [ -x "$build/bin/splam-world-demo" ]; then
  echo "demo: loading config/worlds/corridors.json, ray-casting URG-04LX scans along a path, drawing $out/world.svg"
  "$build/bin/splam-world-demo" --out "$out"
else
  echo "demo: nothing to run yet"
fi
