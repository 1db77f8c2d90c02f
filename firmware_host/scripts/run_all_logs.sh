#!/bin/bash
# Runs splam-offline over every CARMEN log of the shared data (the relations scored where they
# exist) with the shipped config/carmen.toml, and keeps each run's outputs in OUT/<log>/ and the
# maps in OUT/maps/<log>.svg. Usage: firmware_host/scripts/run_all_logs.sh [OUT] (default build/runs)
set -euo pipefail
here=$(cd "$(dirname "$0")/../.." && pwd)
data=${SPLAM_SHARED_DATA:-$here/../shared/data}
out=${1:-$here/build/runs}
bin=$here/build/bin
[ -d "$data/carmen" ] || { echo "run_all_logs: no $data/carmen (set SPLAM_SHARED_DATA)" >&2; exit 77; }
mkdir -p "$out/maps"
for log in "$data"/carmen/*.clf.gz "$data"/carmen/gmapping-corrected/*.log.gz; do
  name=$(basename "$log"); name=${name%%.*}
  rel="$data/carmen/relations/$name.relations"
  args=(--no-progress --carmen "$log" --out "$out/$name")
  [ -f "$rel" ] && args+=(--relations "$rel")
  echo "== $name"
  "$bin/splam-offline" "${args[@]}" | grep -E "^(scans|latency|all|local|mapping)" || { echo "splam-offline failed on $log" >&2; exit 1; }
  cp "$out/$name/map.svg" "$out/maps/$name.svg"
done
