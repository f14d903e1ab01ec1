#!/usr/bin/env bash
# Crash safety of `dpvo train`: kills it with SIGKILL at K random moments
# (default 20; checkpoints every step, so many kills land inside a
# checkpoint write), resumes it each time with --resume, then lets it finish.
# Passes when every resume starts from an intact checkpoint (no exit 2, the
# step it reports never goes back) and the final losses.csv has every step
# from 0 to N - 1 exactly once.
#
#   bash bench/kill_train.sh [K] [N]
#
# DPVO names the binary (default: the release build). Seeded by $RANDOM's
# seed SEED (default 1).
set -euo pipefail
kills=${1:-20}
steps=${2:-60}
root=$(cd "$(dirname "$0")/.." && pwd)
DPVO=${DPVO:-$root/target/release/dpvo}
RANDOM=${SEED:-1}
work=$(mktemp -d)
[ -n "${KEEP:-}" ] && echo "work: $work" || trap 'rm -rf "$work"' EXIT
$DPVO synth --scene urban --frames 12 --seed 3 --size 64x32 --out "$work/data" --sequence 00 >/dev/null 2>&1
cat > "$work/small.json" <<'JSON'
{"spec": {"preset": "custom", "width": 64, "height": 32,
  "enc_widths": [4, 4, 8, 8, 8], "dec_widths": [4, 4, 4, 8, 8],
  "pose_widths": [4, 4, 8, 8, 8], "pose_dec_widths": [4, 4, 4, 8, 8]},
 "batch": 2, "checkpoint_every": 1, "val_every": 0}
JSON
run="$work/run"
# `exec`: the background job is then dpvo itself, so SIGKILL reaches it.
train() {
    exec $DPVO train --data "$work/data" --sequences 00 --out "$run" --config "$work/small.json" --steps "$steps" "$@"
}
last=0
for ((k = 1; k <= kills; k++)); do
    if [ -f "$run/checkpoint.bin" ]; then resume=(--resume); else resume=(); fi
    train "${resume[@]}" > "$work/log$k" 2>&1 &
    pid=$!
    sleep "$(awk -v r=$RANDOM 'BEGIN { printf "%.2f", 0.3 + 2.7 * r / 32767 }')"
    kill -9 $pid 2>/dev/null || true
    wait $pid 2>/dev/null && status=0 || status=$?
    if grep -q "error\|refused\|corrupt" "$work/log$k"; then
        echo "kill $k: the resume failed:"; cat "$work/log$k"; exit 1
    fi
    at=$(sed -n 's/.*starting at step \([0-9]*\).*/\1/p' "$work/log$k" | tail -1)
    if [ -n "$at" ]; then
        if [ "$at" -lt "$last" ]; then echo "kill $k: resumed at step $at after $last"; exit 1; fi
        last=$at
    fi
    rows=$(($(wc -l < "$run/losses.csv") - 1))
    echo "kill $k: status $status, started at step ${at:-?}, losses.csv rows $rows"
done
(train --resume) > "$work/final" 2>&1 || { echo "final resume failed:"; cat "$work/final"; exit 1; }
python3 - "$run/losses.csv" "$steps" <<'PY'
import sys
rows = [l.split(",")[0] for l in open(sys.argv[1]).read().splitlines()[1:]]
steps = [int(s) for s in rows]
want = list(range(int(sys.argv[2])))
assert steps == want, f"losses.csv steps: {len(steps)} rows, missing {sorted(set(want) - set(steps))[:10]}, duplicated {sorted(s for s in set(steps) if steps.count(s) > 1)[:10]}"
print(f"losses.csv: steps 0..{want[-1]} once each after the kills")
PY
