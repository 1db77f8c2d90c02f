#!/usr/bin/env bash
# make eval (fourth part): whole explorations of corridors (seed 1) through faulty links, against
# the clean run. Judged by the reliability issue's limits for byte errors: coverage >= 0.95, ATE
# RMSE at most twice the clean run's, no contact. The other rows are reported with the same
# figures. BUILD/eval/faults/table.md.
#   faults.sh BUILD_DIR [SCENARIO...]   (default: every scenario below)
set -euo pipefail
build=${1:-build}
shift || true
out=$build/eval/faults
src=$(cd "$(dirname "$0")/../.." && pwd)
mkdir -p "$out"

# name | what is added to config/sim.toml (\n between lines)
scenarios=(
  "clean|"
  "flips|[sim.faults.arcos]\nbit_flip_rate = 0.001\n[sim.faults.scip]\nbit_flip_rate = 0.0001"
  "flips-p3dx|[sim.faults.arcos]\nbit_flip_rate = 0.001"
  "drops-dups|[sim.faults.arcos]\ndrop_rate = 0.0005\nduplicate_rate = 0.0005\n[sim.faults.scip]\ndrop_rate = 0.00005\nduplicate_rate = 0.00005"
  "bursts|[sim.faults.arcos]\nburst_rate = 0.0001\nburst_bytes = 8\n[sim.faults.scip]\nburst_rate = 0.00001\nburst_bytes = 8"
)
want=("$@")

for sc in "${scenarios[@]}"; do
  name=${sc%%|*}
  extra=${sc#*|}
  if [ ${#want[@]} -gt 0 ] && [[ ! " ${want[*]} " =~ " $name " ]] && [ "$name" != clean ]; then continue; fi
  cfg=$out/$name.toml
  { cat "$src/config/sim.toml"; printf '\n%b\n' "$extra"; } > "$cfg"
  rm -rf "$out/$name"
  rc=0
  "$build/bin/splamd" --sim --config "$cfg" --world corridors --seed 1 --quiet --out "$out/$name" > "$out/$name.log" 2>&1 || rc=$?
  echo "$rc" > "$out/$name.rc"
  echo "faults.sh: $name exit $rc"
done

python3 - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
rows = []
def load(name):
    p = f"{out}/{name}/summary.json"
    return json.load(open(p)) if os.path.exists(p) else None
clean = load("clean")
lines = ["| faults | exit | coverage | ATE RMSE (m) | contacts | ended | bad SIPs / link losses | bad SCIP frames | control pose error p99 (m) | within the limits |",
         "|---|---|---|---|---|---|---|---|---|---|"]
for name in ["clean", "flips", "flips-p3dx", "drops-dups", "bursts"]:
    s = load(name)
    if s is None: continue
    rc = open(f"{out}/{name}.rc").read().strip()
    links = s.get("links", {})
    a, c = links.get("arcos", {}), links.get("scip", {})
    ok = (s.get("coverage", 0) >= 0.95 and s.get("collisions", 1) == 0 and
          (clean is not None and s.get("ate_rmse_m", 1e9) <= 2 * clean.get("ate_rmse_m", 0)))
    lines.append(f"| {name} | {rc} | {s.get('coverage', 0):.3f} | {s.get('ate_rmse_m', 0):.3f} | {s.get('collisions')} | "
                 f"{s.get('ended_by', '')}, {s.get('duration_s', 0):.0f} s | {a.get('bad_checksums', 0)} / {a.get('link_losses', 0)} | "
                 f"{c.get('bad_frames', 0)} | {s.get('control_pose_error_m', {}).get('p99', 0):.3f} | {'yes' if ok else 'no'} |")
open(f"{out}/table.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
