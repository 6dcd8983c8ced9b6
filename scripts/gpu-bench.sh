#!/usr/bin/env bash
# The prepared GPU run (issue #23): on a machine with a real GPU, the CPU = GPU equivalence
# tests on that adapter, then every `bel bench` on both backends (and, with cargo, the
# criterion benches), into one folder whose results.json names the adapter, holds each test
# binary's pass and fail counts and every bench's own JSON.
#
#   scripts/gpu-bench.sh [OUT]                 build with cargo here, then run (default OUT: results/gpu)
#   scripts/gpu-bench.sh --pack FILE.tar.xz    build here and pack the stripped binaries, for a GPU
#                                              machine without Rust (they need glibc and a Vulkan loader there)
#   scripts/gpu-bench.sh --prebuilt FILE.tar.xz [OUT]
#                                              run a pack's binaries from this checkout's root
#
# BEL_ADAPTER picks the adapter (a substring of its name; default NVIDIA). GPU_BENCH_DEBS names
# a folder of .deb files (a Vulkan loader: libvulkan1) unpacked into / first when the machine
# has no libvulkan, as a bare GPU container may not. GPU_BENCH_QUICK=1
# shrinks every bench to a smoke run (used to check this script on lavapipe). Each step has a
# time limit (GPU_BENCH_STEP_SECONDS, default 240) so that one slow step cannot eat the run;
# a step that runs out is recorded as timed out, not dropped.
set -uo pipefail

ROOT=$(cd "$(dirname "$0")/.." && pwd)
cd "$ROOT" || exit 2
export BEL_ADAPTER=${BEL_ADAPTER:-NVIDIA}
QUICK=${GPU_BENCH_QUICK:-0}
STEP=${GPU_BENCH_STEP_SECONDS:-240}
# The test binaries whose GPU engine is `tests/common`'s: every CPU = GPU equivalence test.
TESTS=(runtime rng gauss_logpdf weights resample table_ops kalman quadrature closest_point geodesic
    dbn_batch dbn_pf slam objectmap articulate register)

die() {
    echo "gpu-bench: $*" >&2
    exit 2
}

# Builds `bel` and the test binaries; prints "name path" per binary.
build() {
    cargo build --release --bin bel >&2 || die "cargo build failed"
    echo "bel $ROOT/target/release/bel"
    local args=()
    for t in "${TESTS[@]}"; do args+=(--test "$t"); done
    cargo test --release --no-run --message-format=json "${args[@]}" 2>/dev/null |
        python3 -c '
import json, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["target"]["kind"] == ["test"]:
        print(m["target"]["name"], m["executable"])
' || die "cargo test --no-run failed"
}

# Copies the binaries `build` names into $1/bin, stripped, with the build's root beside them.
collect() {
    mkdir -p "$1/bin"
    build | while read -r name exe; do cp "$exe" "$1/bin/$name"; done
    [ -x "$1/bin/bel" ] || die "no bel binary was built"
    strip "$1"/bin/* 2>/dev/null || true
    echo "$ROOT" >"$1/ROOT"
}

# One step under the time limit; its exit status (124: timed out) goes to $OUT/steps.tsv.
step() {
    local name=$1
    shift
    local t0=$SECONDS
    timeout "$STEP" "$@" >"$OUT/$name.log" 2>&1
    local rc=$?
    printf '%s\t%s\t%s\n' "$name" "$rc" "$((SECONDS - t0))" >>"$OUT/steps.tsv"
    echo "gpu-bench: $name: exit $rc in $((SECONDS - t0)) s" >&2
}

run() {
    local bin=$1
    mkdir -p "$OUT"
    if [ -n "${GPU_BENCH_DEBS:-}" ] && ! ldconfig -p | grep -q libvulkan; then
        for f in "$GPU_BENCH_DEBS"/*.deb; do dpkg -x "$f" /; done
        ldconfig
    fi
    : >"$OUT/steps.tsv"
    # The tests find bel's data through the build machine's checkout path: point it here.
    local built
    built=$(cat "$bin/../ROOT")
    if [ "$built" != "$ROOT" ] && [ ! -e "$built" ]; then
        mkdir -p "$(dirname "$built")" && ln -s "$ROOT" "$built"
    fi
    # ... and the CLI tests run the build's `bel` there.
    if [ ! -x "$built/target/release/bel" ]; then
        mkdir -p "$built/target/release" && cp "$bin/bel" "$built/target/release/bel"
    fi
    "$bin/bel" info --json >"$OUT/info.json" 2>"$OUT/info.log" || die "bel info failed: $(cat "$OUT/info.log")"
    for t in "${TESTS[@]}"; do
        [ -x "$bin/$t" ] && step "test_$t" "$bin/$t" --test-threads="$(nproc)"
    done
    local b=("$bin/bel" --quiet --data "$ROOT/data" bench)
    if [ "$QUICK" = 1 ]; then
        step bench_kernels "${b[@]}" kernels --sizes 1000,100000 --threads 1 --min-seconds 0.05 --out "$OUT"
        step bench_infer "${b[@]}" infer --networks alarm,insurance --reps 1 --batch 100 --out "$OUT"
        step bench_dbn "${b[@]}" dbn --sequences 64 --steps 5 --out "$OUT"
        step bench_hybrid "${b[@]}" hybrid --models two_tanks:5 --methods prune:5,hybrid:5,rbpf:100 --sequences 10 \
            --backend all --out "$OUT"
        step bench_closest "${b[@]}" closest --meshes finger/finger0.ply --queries 1000 --threads 1 --reps 1 --out "$OUT"
        step bench_geodesic "${b[@]}" geodesic --meshes finger/finger0.ply --sources 1,10 --out "$OUT"
        step bench_bp "${b[@]}" bp --labels 4,8 --reps 2 --out "$OUT"
    else
        step bench_kernels "${b[@]}" kernels --threads "1,$(nproc)" --out "$OUT"
        step bench_infer "${b[@]}" infer --reps 3 \
            --networks alarm,hailfinder,insurance,water,win95pts,andes,pigs,pathfinder --out "$OUT"
        step bench_dbn "${b[@]}" dbn --out "$OUT"
        step bench_hybrid "${b[@]}" hybrid --models manoeuvring_target:10,two_tanks:8 \
            --methods prune:20,hybrid:5,hybrid:20,gpb2,imm,hybrid:5:decompose=auto,hybrid:20:lag=3,rbpf:1000,rbpf:10000 --backend all --out "$OUT"
        step bench_closest "${b[@]}" closest --threads "1,$(nproc)" --out "$OUT"
        step bench_geodesic "${b[@]}" geodesic --out "$OUT"
        step bench_bp "${b[@]}" bp --out "$OUT"
        step bench_slam "${b[@]}" slam --out "$OUT"
    fi
    if [ "$WITH_CARGO" = 1 ] && [ "$QUICK" != 1 ]; then
        step criterion_kernels cargo bench --bench kernels
        step criterion_infer cargo bench --bench infer
    fi
    summarise
}

# results.json: the adapter, each step's exit status and seconds, each test binary's counts,
# and every bench's own JSON.
summarise() {
    python3 - "$OUT" <<'EOF'
import json, os, re, sys
out = sys.argv[1]
doc = {"info": json.load(open(os.path.join(out, "info.json"))), "steps": {}, "tests": {}, "benches": {}}
for line in open(os.path.join(out, "steps.tsv")):
    name, rc, seconds = line.rstrip("\n").split("\t")
    doc["steps"][name] = {"exit": int(rc), "timed_out": rc == "124", "seconds": int(seconds)}
    if name.startswith("test_"):
        text = open(os.path.join(out, name + ".log"), errors="replace").read()
        counts = re.findall(r"test result: \w+\. (\d+) passed; (\d+) failed", text)
        failed = re.findall(r"^test (\S+) \.\.\. FAILED", text, re.M)
        doc["tests"][name[5:]] = {
            "passed": sum(int(p) for p, _ in counts),
            "failed": sum(int(f) for _, f in counts),
            "failures": failed,
            "exit": int(rc),
        }
for f in sorted(os.listdir(out)):
    if f.startswith("bench_") and f.endswith(".json"):
        doc["benches"][f[6:-5]] = json.load(open(os.path.join(out, f)))
json.dump(doc, open(os.path.join(out, "results.json"), "w"), indent=1)
bad = {k: v for k, v in doc["tests"].items() if v["failed"] or v["exit"]}
print("gpu-bench: results.json written; tests failing:", ", ".join(bad) or "none")
EOF
}

WITH_CARGO=0
case "${1:-}" in
--pack)
    [ $# -eq 2 ] || die "usage: $0 --pack FILE.tar.xz"
    tmp=$(mktemp -d)
    collect "$tmp"
    tar -C "$tmp" -cJf "$2" bin ROOT || die "tar failed"
    rm -rf "$tmp"
    ls -l "$2"
    ;;
--prebuilt)
    [ $# -ge 2 ] || die "usage: $0 --prebuilt FILE.tar.xz [OUT]"
    OUT=${3:-$ROOT/results/gpu}
    tmp=$(mktemp -d)
    tar -C "$tmp" -xJf "$2" || die "cannot unpack $2"
    run "$tmp/bin"
    ;;
-h | --help) sed -n '2,19p' "$0" ;;
*)
    OUT=${1:-$ROOT/results/gpu}
    WITH_CARGO=1
    tmp=$(mktemp -d)
    collect "$tmp"
    run "$tmp/bin"
    ;;
esac
