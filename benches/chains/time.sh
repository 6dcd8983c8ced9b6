#!/usr/bin/env bash
# Times `bel infer` on the chains of generate.py (the hardening issue's "super-linear cost on
# trivial structures"): binary chains of 5k, 20k and 200k variables as BIF and UAI, and
# linear-Gaussian chains of 1k, 2k and 100k nodes as bel's CLG JSON, each without evidence and
# with evidence on its last variable.
#
#   cargo build --release
#   benches/chains/time.sh [DIR] [BEL]     # DIR: where the files go (default /tmp/bel-chains)
#
# BEL defaults to target/release/bel (or $CARGO_TARGET_DIR/release/bel). Prints one line per
# run: file, evidence, wall seconds, peak resident memory. TIMEOUT (seconds, default 600) stops
# a run that takes too long.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
dir="${1:-/tmp/bel-chains}"
bel="${2:-${CARGO_TARGET_DIR:-$here/../../target}/release/bel}"
timeout="${TIMEOUT:-600}"
[ -f "$dir/clg_chain_100k.json" ] || python3 "$here/generate.py" "$dir"
run() {
    local file="$1" evidence="$2" out
    if out=$( { /usr/bin/time -f "%e %M" timeout "$timeout" "$bel" infer "$dir/$file" ${evidence:+--evidence "$evidence"} >/dev/null; } 2>&1 ); then
        read -r secs kb <<<"$(tail -1 <<<"$out")"
        printf '%-22s %-14s %8.2f s %8d MB\n' "$file" "${evidence:-none}" "$secs" "$((kb / 1024))"
    else
        printf '%-22s %-14s   > %s s (or failed)\n' "$file" "${evidence:-none}" "$timeout"
    fi
}
for n in 5k:4999 20k:19999 200k:199999; do
    tag="${n%%:*}" last="${n##*:}"
    run "chain_$tag.bif" ""
    run "chain_$tag.bif" "X$last=a"
    run "chain_$tag.uai" ""
    run "chain_$tag.uai" "$last=0"
done
for n in 1k:999 2k:1999 100k:99999; do
    tag="${n%%:*}" last="${n##*:}"
    run "clg_chain_$tag.json" ""
    run "clg_chain_$tag.json" "X$last=7.5"
done
