#!/usr/bin/env bash
# Soak: dpvo-fw over N frames (default 10 000) of a synthetic sequence played
# in a loop (FRAMES distinct frames, linked over and over), with the shipped
# image. Prints the report's allocations in the loop and latency, the same
# for a run of N/10 frames, and the resident memory sampled every second
# while each runs (the feed decodes every frame before the loop, so memory
# grows with N before the loop and must stay flat inside it).
#
#   bash bench/soak.sh [N] [FRAMES]
#
# DPVO and DPVO_FW name the binaries (default: the release builds).
set -euo pipefail
n=${1:-10000}
distinct=${2:-300}
root=$(cd "$(dirname "$0")/.." && pwd)
DPVO=${DPVO:-$root/target/release/dpvo}
DPVO_FW=${DPVO_FW:-$root/target/release/dpvo-fw}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
$DPVO synth --scene tunnel --frames "$distinct" --seed 9100 --out "$work/src" --sequence 00 >/dev/null 2>&1
echo "| frames | allocations in the loop | latency p50 / p99 / max, ms | loop frames/s | resident memory in the loop, min / max |"
echo "|---|---|---|---|---|"
for m in $((n / 10)) "$n"; do
    seq_dir="$work/loop$m/sequences/00"
    mkdir -p "$seq_dir/image_2"
    cp "$work/src/sequences/00/calib.txt" "$seq_dir/"
    for ((k = 0; k < m; k++)); do
        ln -s "$work/src/sequences/00/image_2/$(printf %06d $((k % distinct))).png" "$seq_dir/image_2/$(printf %06d "$k").png"
    done
    $DPVO_FW run --flash "$root/models/tiny.dpvo" --data "$work/loop$m" --sequence 00 --out "$work/out$m" --json > "$work/r$m.json" 2>"$work/e$m.txt" &
    pid=$!
    : > "$work/rss$m.txt"
    while kill -0 $pid 2>/dev/null; do
        awk '/VmRSS/ {print $2}' /proc/$pid/status 2>/dev/null >> "$work/rss$m.txt" || true
        grep -q "running" "$work/e$m.txt" && echo loop >> "$work/rss$m.txt"
        sleep 1
    done
    wait $pid
    python3 - "$work/r$m.json" "$work/rss$m.txt" "$m" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
lines = open(sys.argv[2]).read().split()
# RSS samples after the feed reported "running" (the loop), kB.
loop = [int(x) for x in lines[lines.index("loop") + 1:] if x != "loop"] if "loop" in lines else []
rss = f"{min(loop) / 1024:.1f} / {max(loop) / 1024:.1f} MiB over {len(loop)} samples" if loop else "no sample inside the loop"
print(f"| {sys.argv[3]} | {r['allocations_in_loop']} | {r['latency_ms_p50']:.2f} / {r['latency_ms_p99']:.2f} / {r['latency_ms_max']:.2f} | {r['loop_fps']:.1f} | {rss} |")
PY
done
