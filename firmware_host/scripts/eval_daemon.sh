#!/usr/bin/env bash
# make eval (second part): splamd --sim over seeds in every world, through the real drivers and the
# emulated devices. One line per run in BUILD/eval/daemon/runs.csv, a table per world in
# BUILD/eval/daemon/table.md.
#   eval_daemon.sh BUILD_DIR [SEEDS] [WORLDS]
set -euo pipefail
build=${1:-build}
seeds=${2:-"1 2 3 4 5 6 7 8 9 10"}
worlds=${3:-"corridors rotunda office twin-wards atrium"}
out=$build/eval/daemon
mkdir -p "$out"
runs=$out/runs.csv
echo "world,seed,exit,coverage,complete,collisions,ate_rmse_m,odom_ate_rmse_m,max_heading_err_deg,duration_s,wall_s" > "$runs"
run_one() {  # world seed
  local w=$1 s=$2 dir=$out/$1-$2 rc=0
  rm -rf "$dir"
  "$build/bin/splamd" --sim --world "$w" --seed "$s" --quiet --out "$dir" > "$dir.log" 2>&1 || rc=$?
  local f=$dir/summary.json
  get() { grep -o "\"$1\": *[^,}]*" "$f" 2>/dev/null | head -1 | sed 's/.*: *//'; }
  echo "$w,$s,$rc,$(get coverage),$(get exploration_complete),$(get collisions),$(get ate_rmse_m),$(get odom_ate_rmse_m),$(get max_heading_err_deg),$(get duration_s),$(get wall_s)"
}
export -f run_one
export build out
# One run per core: each run's threads take turns, so a run uses about one core.
for w in $worlds; do for s in $seeds; do echo "$w $s"; done; done |
  xargs -P "$(nproc)" -n 2 bash -c 'run_one "$0" "$1"' >> "$runs"
{
  echo "| world | seeds | exit 0 | coverage >= 0.98 | complete | contacts | mean ATE (m) | ATE <= 5 cm | worst ATE (m) | mean odometry ATE (m) | mean simulated (s) | mean wall (s) |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|"
  sort -t, -k1,1 -k2,2n <(tail -n +2 "$runs") | awk -F, '
    { k=$1; n[k]++; if ($3==0) ok0[k]++; if ($4>=0.98) c98[k]++; if ($5=="true") done[k]++; col[k]+=$6;
      ate[k]+=$7; if ($7<=0.05) a5[k]++; if ($7>worst[k]) worst[k]=$7; odo[k]+=$8; dur[k]+=$10; wall[k]+=$11 }
    END { for (k in n)
      printf "| %s | %d | %d | %d | %d | %d | %.3f | %d | %.3f | %.1f | %.0f | %.0f |\n", k, n[k], ok0[k], c98[k], done[k],
        col[k], ate[k]/n[k], a5[k], worst[k], odo[k]/n[k], dur[k]/n[k], wall[k]/n[k] }' | sort
} > "$out/table.md"
cat "$out/table.md"
