#!/usr/bin/env bash
# Side-by-side training step: dpvo (with its training kernels and with the Burn
# operations they replace) against PyTorch on the same networks and loss
# terms, at 1 and 2 threads, one table with the ratio to PyTorch.
#
#   bash bench/train_compare.sh [STEPS] [ROUNDS]     (default: 10 steps, 2 rounds)
#
# Each round runs the three engines one after another at 1 thread, then at 2;
# the table gives each engine's median over the rounds of its median step, so
# a load that comes and goes hits all three alike. Needs python3 with
# `pip install torch`. Uses $DPVO as the dpvo command when set (e.g.
# DPVO=target/release/dpvo), else `cargo run --release -p dpvo-trainer --`.
# See bench/README.md, "Training step".
set -euo pipefail
cd "$(dirname "$0")/.."

steps="${1:-10}"
rounds="${2:-2}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

if [[ -n "${DPVO:-}" ]]; then
    read -r -a dpvo <<< "$DPVO"
else
    cargo build --release -q -p dpvo-trainer
    dpvo=(target/release/dpvo)
fi

for r in $(seq "$rounds"); do
    for t in 1 2; do
        echo "train_compare.sh: round $r, $t thread(s) ..." >&2
        "${dpvo[@]}" bench-train --threads "$t" --steps "$steps" --json > "$work/dpvo-$t-$r.json"
        "${dpvo[@]}" bench-train --threads "$t" --steps "$steps" --reference-ops --json > "$work/ref-$t-$r.json"
        python3 bench/train_step_torch.py --threads "$t" --steps "$steps" --json > "$work/torch-$t-$r.json"
    done
done

python3 - "$work" "$rounds" <<'EOF'
import json, statistics, sys

work, rounds = sys.argv[1], int(sys.argv[2])
keys = ["step_ms", "depth_forward_ms", "pose_forward_ms", "warps_losses_ms", "backward_ms", "optimizer_ms"]

def load(engine, t):
    runs = [json.load(open(f"{work}/{engine}-{t}-{r}.json")) for r in range(1, rounds + 1)]
    out = {k: statistics.median(run[k] for run in runs) for k in keys}
    out["name"] = runs[0].get("version", runs[0]["engine"])
    return out

print("one training step of the tiny networks (batch 4, 192x64), median over %d round(s)" % rounds)
print()
print("| engine | threads | steps/s | step ms | DepthNet fwd | PoseNet fwd | warps + losses | backward | optimizer | steps/s ÷ PyTorch's |")
print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
for t in (1, 2):
    torch = load("torch", t)
    for engine, label in (("dpvo", "dpvo"), ("ref", "dpvo, reference ops"), ("torch", "PyTorch " + torch["name"])):
        e = load(engine, t)
        ratio = torch["step_ms"] / e["step_ms"]
        print("| %s | %d | %.2f | %.0f | %.0f | %.0f | %.0f | %.0f | %.0f | %.2f |" % (
            label, t, 1e3 / e["step_ms"], e["step_ms"], e["depth_forward_ms"], e["pose_forward_ms"],
            e["warps_losses_ms"], e["backward_ms"], e["optimizer_ms"], ratio))
EOF
