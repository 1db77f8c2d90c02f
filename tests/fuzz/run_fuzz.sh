#!/usr/bin/env bash
# make fuzz: configures and builds the libFuzzer targets with clang in BUILD (its own build dir,
# never the product's), then runs each for SECONDS on a scratch corpus in BUILD/corpus/<target>
# (where libFuzzer adds what it finds), seeded from tests/fuzz/corpus/<target> (only read) and,
# when SPLAM_SHARED_DATA is there, small samples cut from the real data (kept in BUILD only: those
# files are not the project's to commit). Prints executions, coverage and crashes per target;
# fails on any crash. Crash inputs land in BUILD/artifacts.
# Usage: run_fuzz.sh BUILD SECONDS JOBS "TARGETS"
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=$1 seconds=$2 jobs=$3 targets=${4:-arcos scip config world recording carmen}
shared=${SPLAM_SHARED_DATA:-$root/../shared/data}

cmake -S "$root/tests/fuzz" -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DSPLAM_FUZZ=ON > /dev/null
cmake --build "$build" -j "$jobs" $(for t in $targets; do echo --target "fuzz_$t"; done)
mkdir -p "$build/artifacts" "$build/logs"
for t in $targets; do mkdir -p "$build/corpus/$t"; done

# Samples of the real data, small so that libFuzzer's mutations stay fast.
if [ -d "$shared" ]; then
  urg="$shared/scip/urg04lx-ug01-gd-0044-0725-01.bin"
  # The target's first byte picks the chunk size: 0x7f feeds whole 128-byte reads.
  [ -f "$urg" ] && [ -d "$build/corpus/scip" ] && { printf '\x7f'; cat "$urg"; } > "$build/corpus/scip/shared-urg04lx-gd"
  if [ -d "$build/corpus/carmen" ]; then
    for log in "$shared"/carmen/*.clf.gz "$shared"/carmen/gmapping-corrected/*; do
      [ -f "$log" ] || continue
      name=shared-$(basename "$log" | sed 's/[^A-Za-z0-9.-]/_/g')
      # The first lines after the comments (ODOM, FLASER, PARAM, NEFF) as text, and gzip-compressed.
      { zcat -f "$log" | grep -v '^#' | head -n 3 | head -c 6000; } > "$build/corpus/carmen/$name.txt" 2>/dev/null || true
      gzip -9nc "$build/corpus/carmen/$name.txt" > "$build/corpus/carmen/$name.gz"
    done
  fi
else
  echo "fuzz: $shared absent, repository seeds only"
fi

failed=0
printf '\n%-10s %12s %8s %8s %8s  %s\n' target execs cov ft crashed log
for t in $targets; do
  log="$build/logs/$t.log"
  rc=0
  "$build/bin/fuzz_$t" -max_total_time="$seconds" -timeout=25 -print_final_stats=1 \
    -artifact_prefix="$build/artifacts/$t-" "$build/corpus/$t" "$root/tests/fuzz/corpus/$t" \
    > "$log" 2>&1 || rc=$?
  # The last status line holds the coverage reached; the final stats the executions.
  last=$(grep -E '^#[0-9]+.*cov: ' "$log" | tail -n 1 || true)
  execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log")
  [ -n "$execs" ] || execs=$(sed -E 's/^#([0-9]+).*/\1/' <<<"$last")
  cov=$(sed -E 's/.*cov: ([0-9]+).*/\1/' <<<"$last")
  ft=$(sed -E 's/.*ft: ([0-9]+).*/\1/' <<<"$last")
  crashed=no
  if [ "$rc" -ne 0 ]; then crashed="yes (exit $rc)"; failed=1; fi
  printf '%-10s %12s %8s %8s %8s  %s\n' "$t" "${execs:-?}" "${cov:-?}" "${ft:-?}" "$crashed" "$log"
done
if [ "$failed" -ne 0 ]; then
  echo "fuzz: a target crashed; the inputs are in $build/artifacts, the reports in $build/logs"
  exit 1
fi
