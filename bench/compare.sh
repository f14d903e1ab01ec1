#!/usr/bin/env bash
# Side-by-side: the core (optimized and reference kernels), tract and ONNX
# Runtime on the same network and weights, one table with ratios.
#
#   bash bench/compare.sh [PRESET] [THREADS] [FRAMES]      (default: tiny 1, frames as dpvo bench)
#
# Needs python3 with `pip install onnxruntime numpy`. Uses $DPVO as the dpvo
# command when set (e.g. DPVO=target/release/dpvo), else builds and runs it
# with `cargo run --release -p dpvo-trainer --`. See bench/README.md.
set -euo pipefail
cd "$(dirname "$0")/.."

preset="${1:-tiny}"
threads="${2:-1}"
frames="${3:-}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

if [[ -n "${DPVO:-}" ]]; then
    read -r -a dpvo <<< "$DPVO"
else
    dpvo=(cargo run --release -q -p dpvo-trainer --)
fi
frames_arg=()
if [[ -n "$frames" ]]; then
    frames_arg=(--frames "$frames")
fi

echo "compare.sh: dpvo bench --preset $preset --threads $threads ..." >&2
"${dpvo[@]}" bench --preset "$preset" --threads "$threads" "${frames_arg[@]}" --json --onnx-dir "$work/onnx" > "$work/dpvo.json"
ort_frames="$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["frames"])' "$work/dpvo.json")"
echo "compare.sh: ONNX Runtime, $threads intra-op thread(s), $ort_frames frame(s) ..." >&2
python3 bench/onnxruntime_bench.py --onnx-dir "$work/onnx" --threads "$threads" --frames "$ort_frames" > "$work/ort.json"

python3 - "$work/dpvo.json" "$work/ort.json" <<'EOF'
import json, sys

d = json.load(open(sys.argv[1]))
o = json.load(open(sys.argv[2]))
gflop, peak, core = d["gflop_per_frame"], d["peak_gflops"], d["core_ms_per_frame"]
rows = [
    ("dpvo core, optimized (f16)", core, d["core_depth_ms"], d["core_pose_ms"], d["threads"]),
    ("dpvo core, reference (f16)", d["core_ref_ms_per_frame"], d["core_ref_depth_ms"], d["core_ref_pose_ms"], d["threads"]),
    ("tract (f32)", d["tract_ms_per_frame"], d["tract_depth_ms"], d["tract_pose_ms"], d.get("tract_threads", 1)),
    ("ONNX Runtime %s (f32)" % o["onnxruntime"], o["ort_ms_per_frame"], o["ort_depth_ms"], o["ort_pose_ms"], o["threads"]),
]
print("preset %s %s, %.3f GFLOP/frame, %d thread(s) requested, FMA peak %.1f GFLOP/s (%s), median of %d frame(s)"
      % (d["preset"], d["size"], gflop, d["threads"], peak, d["peak_isa"], d["frames"]))
print()
print("| engine | threads | ms/frame | depth ms | pose ms | GFLOP/s | % of peak | ms / core ms |")
print("|---|---:|---:|---:|---:|---:|---:|---:|")
for name, ms, dm, pm, t in rows:
    g = gflop / (ms / 1e3)
    print("| %s | %d | %.2f | %.2f | %.2f | %.1f | %.1f | %.2f |" % (name, t, ms, dm, pm, g, 100 * g / peak, ms / core))
print()
print("ms / core ms > 1: the core is that many times faster. optimized vs reference bit-exact: %s"
      % str(d["opt_vs_ref_bit_exact"]).lower())
EOF
