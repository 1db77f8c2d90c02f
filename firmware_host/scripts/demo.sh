#!/usr/bin/env bash
# `make demo`: the daemon on the simulated robot. splamd --sim starts the emulated P3DX (ARCOS) and
# URG-04LX (SCIP 2.0) on pseudo-terminals in a world and runs the unchanged daemon against them
# through its real drivers: it explores by a Sensor-based Random Tree until nothing is left,
# returns to the start and stops, localizing and mapping at every scan. Then the headline figures.
set -euo pipefail
build=${1:-build}
world=${SPLAM_DEMO_WORLD:-corridors}
out=${SPLAM_DEMO_OUT:-$build/demo/$world}
rm -rf "$out"
mkdir -p "$out"

echo "demo: splamd --sim --world $world --out $out"
echo "  (the emulated P3DX and URG-04LX on ptys in $out/devices; the daemon's threads, drivers,"
echo "   localizer, SRT planner and controller as on the robot; simulated time, as fast as it goes)"
"$build/bin/splamd" --sim --world "$world" --out "$out"
python3 - "$out" <<'EOF'
import json, sys
out = sys.argv[1]
s = json.load(open(out + "/summary.json"))
print()
print(f"demo: done in {s['wall_s']:.0f} s of wall time for {s['duration_s']:.0f} s simulated ({s['ended_by']})")
print(f"  coverage {s['coverage']:.3f}, exploration complete: {s['exploration_complete']}, collisions {s['collisions']}")
print(f"  ATE RMSE {s['ate_rmse_m']:.3f} m (odometry alone {s['odom_ate_rmse_m']:.2f} m), "
      f"worst heading {s['max_heading_err_deg']:.2f} deg")
print(f"  {s['features']} map features, {s['srt_nodes']} tree nodes, {s['scans']} scans, "
      f"{s['distance_m']:.0f} m driven, allocations after start-up {s['allocations_after_init']}")
print(f"  per-scan pipeline p99 {s['latency_us']['p99']:.0f} us; scan to command p50 "
      f"{s['latency_e2e_us']['p50']:.0f} us")
print(f"  open {out}/map.svg (splines, SRT tree, estimated, odometry and true paths); "
      f"summary.json, trajectory.csv, map.json, map.pgm/yaml, events.log beside it")
EOF
