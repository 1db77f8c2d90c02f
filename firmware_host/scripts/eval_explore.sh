#!/usr/bin/env bash
# make eval: exploration over seeds in every world (sim-tour --explore): the localization-aware
# SRT, the SRT scoring by new area alone, and the frontier baseline. One line per run in BUILD/eval/explore/runs.csv and
# a table per world and mode in BUILD/eval/explore/table.md (the README's figures).
#   eval_explore.sh BUILD_DIR [SEEDS] [WORLDS]
set -euo pipefail
build=${1:-build}
seeds=${2:-"1 2 3 4 5 6 7 8 9 10"}
worlds=${3:-"corridors rotunda office twin-wards atrium"}
out=$build/eval/explore
mkdir -p "$out"
runs=$out/runs.csv
echo "world,mode,seed,coverage,complete,collisions,ate_rmse_m,odom_ate_rmse_m,online_max_heading_err_deg,time_to_95_s,path_to_95_m,duration_s,low_quality_fraction,srt_nodes" > "$runs"
jobs=$(nproc)
run_one() {  # world mode seed
  local w=$1 m=$2 s=$3 dir=$out/$1-$2-$3
  local extra=""
  [ "$m" = "area" ] && extra="--pure-area"
  [ "$m" = "frontier" ] && extra="--explorer frontier"
  "$build/bin/sim-tour" --explore --world "$w" --seed "$s" --out "$dir" $extra > "$dir.log" 2>&1 || true
  # summary.json is one key a line: pick the numbers out without a JSON tool.
  local f=$dir/summary.json
  get() { grep -o "\"$1\": *[^,}]*" "$f" | head -1 | sed 's/.*: *//'; }
  echo "$w,$m,$s,$(get coverage),$(get exploration_complete),$(get collisions),$(get ate_rmse_m),$(get odom_ate_rmse_m),$(get online_max_heading_err_deg),$(get time_to_95_s),$(get path_to_95_m),$(get duration_s),$(get low_quality_fraction),$(get srt_nodes)"
}
export -f run_one
export build out
for w in $worlds; do for m in ${MODES:-srt area frontier}; do for s in $seeds; do echo "$w $m $s"; done; done; done |
  xargs -P "$jobs" -n 3 bash -c 'run_one "$0" "$1" "$2"' >> "$runs"
{
  echo "| world | explorer | seeds | coverage >= 0.98 | complete | collisions | mean coverage | mean ATE (m) | ATE <= 5 cm and heading <= 1.5 deg | mean odometry ATE (m) | mean time to 95 % (s) | mean path to 95 % (m) | scans below min_quality |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  sort -t, -k1,1 -k2,2 <(tail -n +2 "$runs") | awk -F, '
    { k=$1","$2; n[k]++; cov[k]+=$4; if ($4>=0.98) c98[k]++; if ($5=="true") done[k]++; col[k]+=$6;
      ate[k]+=$7; odo[k]+=$8; if ($7<=0.05 && $9<=1.5) ok[k]++; if ($10>=0) {t95[k]+=$10; p95[k]+=$11; n95[k]++}
      lq[k]+=$13 }
    END { for (k in n) { split(k, a, ",");
      printf "| %s | %s | %d | %d | %d | %d | %.4f | %.4f | %d | %.2f | %s | %s | %.5f |\n", a[1], (a[2]=="srt"?"SRT, localization-aware":(a[2]=="area"?"SRT, new area alone":"frontier baseline")),
        n[k], c98[k], done[k], col[k], cov[k]/n[k], ate[k]/n[k], ok[k], odo[k]/n[k],
        (n95[k]?sprintf("%.0f", t95[k]/n95[k]):"-"), (n95[k]?sprintf("%.0f", p95[k]/n95[k]):"-"), lq[k]/n[k] } }' | sort
} > "$out/table.md"
cat "$out/table.md"
