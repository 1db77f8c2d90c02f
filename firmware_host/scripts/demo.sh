#!/usr/bin/env bash
# `make demo`: runs the most complete end-to-end piece the project has today and says what it ran.
# Today (no daemon yet): the simulated P3DX + URG-04LX in lockstep exploring the default world by
# itself (the SRT planner choosing targets, the controller driving to them), localizing and mapping
# with the B-spline core at every scan, writing the run outputs of shared/specs/run-outputs.md; and
# the world drawn with ray-cast scans.
set -euo pipefail
build=${1:-build}
out=${SPLAM_DEMO_OUT:-$build/demo}
mkdir -p "$out"
bin="$build/bin"

echo "demo 1/2: splam-world-demo: loading config/worlds/corridors.json, ray-casting URG-04LX scans along its tour -> $out/world/world.svg"
"$bin/splam-world-demo" --out "$out/world"

echo
echo "demo 2/2: sim-tour --explore: the simulated P3DX (odometry error of a real robot) and URG-04LX (1% range"
echo "  noise, swept beam by beam) explore corridors by a Sensor-based Random Tree until nothing is left,"
echo "  then return to the start; features, association, pose correction and map update at every scan"
echo "  -> $out/explore-corridors/ (summary.json, trajectory.csv, map.json, map.svg with the tree, map.pgm/yaml, events.log)"
"$bin/sim-tour" --explore --world corridors --out "$out/explore-corridors"
echo
echo "demo: done. Open $out/explore-corridors/map.svg (map splines, SRT tree, estimated, odometry and true paths)."
