#!/usr/bin/env bash
# Runs every fuzz target for SECONDS (default 600), two at a time, logging to fuzz/logs/.
set -euo pipefail
cd "$(dirname "$0")"
seconds="${1:-600}"
mkdir -p logs
export RUSTC_BOOTSTRAP=1
targets=(bif xmlbif hugin uai clg_json dbn_json expression sequences evidence_csv meshes victoria)
cargo fuzz build --sanitizer none 2>&1 | tail -3
run() {
  nice -n 10 cargo fuzz run --sanitizer none "$1" "corpus/$1" -- \
    -max_total_time="$seconds" -rss_limit_mb=4096 -max_len=65536 -print_final_stats=1 > "logs/$1.log" 2>&1 \
    && echo "$1: ok" || echo "$1: FAILED (see logs/$1.log)"
}
for ((i = 0; i < ${#targets[@]}; i += 2)); do
  run "${targets[i]}" &
  if ((i + 1 < ${#targets[@]})); then run "${targets[i + 1]}" & fi
  wait
done
