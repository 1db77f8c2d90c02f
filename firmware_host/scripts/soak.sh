#!/usr/bin/env bash
# make eval (third part): the soak. splamd --sim explores corridors, then patrols between its tree
# nodes until 2 h of robot time, with the URG's 24-bit timer started 77 s before its wrap (the P3DX's
# 15-bit position counters wrap every 32.8 m of travel on their own). Reported, not judged: resident
# memory at the end against just after the exploration (the map no longer grows), and the per-scan
# pipeline's latency in the last 10 minutes against the first 10. BUILD/eval/soak/report.md.
#   soak.sh BUILD_DIR [PATROL_UNTIL_S]
set -euo pipefail
build=${1:-build}
until_s=${2:-7200}
out=$build/eval/soak
rm -rf "$out"
mkdir -p "$out"
rc=0
"$build/bin/splamd" --sim --world corridors --seed 1 --patrol-until "$until_s" --urg-timer-start 16700000 \
  --quiet --out "$out/run" > "$out/run.log" 2>&1 || rc=$?
python3 - "$out" "$rc" <<'PY'
import json, re, sys
out, rc = sys.argv[1], int(sys.argv[2])
s = json.load(open(f"{out}/run/summary.json"))
events = open(f"{out}/run/events.log").read()
m = re.search(r"^([0-9.]+) exploration finished", events, re.M)
explored_s = float(m.group(1)) if m else None
rss = s.get("rss_kib", [])
after = [kib for t, kib in rss if explored_s is not None and t >= explored_s]
end_kib = rss[-1][1] if rss else 0
first_kib = after[0] if after else 0
f, l = s.get("latency_us_first_10min", {}), s.get("latency_us_last_10min", {})
def pct(a, b): return 100.0 * (b - a) / a if a else float("nan")
lines = [
  f"# Soak: corridors seed 1, patrol until {s.get('duration_s', 0):.0f} s of robot time",
  "",
  f"exit {rc}; ended by: {s.get('ended_by')}; wall {s.get('wall_s', 0):.0f} s; distance {s.get('distance_m', 0):.0f} m; scans {s.get('scans')}",
  f"coverage {s.get('coverage', 0):.3f}; ATE RMSE {s.get('ate_rmse_m', 0):.3f} m; contacts {s.get('collisions')}; allocations after init {s.get('allocations_after_init')}",
  f"exploration finished at {explored_s} s",
  "",
  "| measure | first | last | change |",
  "|---|---|---|---|",
  f"| resident memory (KiB): after the exploration / at the end | {first_kib:.0f} | {end_kib:.0f} | {pct(first_kib, end_kib):+.1f} % (limit 5 %) |",
  f"| per-scan pipeline p50 (us): first / last 10 min | {f.get('p50', 0):.0f} | {l.get('p50', 0):.0f} | {pct(f.get('p50', 0), l.get('p50', 0)):+.1f} % (limit 20 %) |",
  f"| per-scan pipeline p99 (us): first / last 10 min | {f.get('p99', 0):.0f} | {l.get('p99', 0):.0f} | {pct(f.get('p99', 0), l.get('p99', 0)):+.1f} % (limit 20 %) |",
]
open(f"{out}/report.md", "w").write("\n".join(lines) + "\n")
print("\n".join(lines))
PY
