#!/usr/bin/env bash
# The paper's ablation on this project's benchmark: six arms of stage-1
# training, one step budget each, SEEDS seeds each, every run exported the
# way the shipped image is (mirror average and photometric refinement flags)
# and scored by bench/heldout_eval.sh on the short and long held-out
# sequences, with and without the refinement. Then
# `python3 bench/ablation_table.py WORK` prints the table.
#
#   bash bench/ablation.sh WORK [STEPS] [SEEDS]
#
# STEPS (default 2000) is each run's number of training steps, the same for
# every arm (the paper's protocol: equal updates, whatever a step costs; a
# step count is also immune to the machine's other load, where a wall
# budget is not). Each run's steps/s is in RUN/summary.json. SEEDS (default
# 2) is the seeds per arm (1, 2, ...), taken seed by seed so that every arm
# has one seed before any has two. Resumable: run the same command again; a
# finished run is skipped, an interrupted one resumes from its last
# checkpoint, a scored one is not scored again. DPVO names the binary
# (default: the release build through cargo); ARMS, a space-separated list,
# runs only those arms.
#
# Arms (docs/training.md, "The paper's ablation"):
#   shipped       residual field off, no geometry term: the shipped recipe's stage 1
#   paper         every term of the paper, residual field on (the default config)
#   no-geometry   the paper without the geometry-consistency term
#   no-occlusion  the paper without the occlusion mask
#   no-de         the paper without the DE modules
#   no-residual   the paper without the residual translation field
set -euo pipefail
work=$1
steps=${2:-2000}
seeds=${3:-2}
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/.." && pwd)
DPVO=${DPVO:-"cargo run --release -q --manifest-path $REPO/Cargo.toml -p dpvo-trainer --"}
mkdir -p "$work/runs" "$work/images" "$work/eval"
data="$work/data"
# The shipped recipe's training and validation sequences (models/train_tiny.sh).
while read -r nn scene seed; do
    if [ ! -f "$data/poses/$nn.txt" ]; then
        movers=""
        [ "$scene" = urban ] && movers="--movers 3"
        # shellcheck disable=SC2086
        $DPVO synth --scene "$scene" --frames 400 --seed "$seed" $movers --out "$data" --sequence "$nn" >/dev/null
    fi
done <<< "10 tunnel 101
11 tunnel 102
20 urban 201
21 urban 202
12 tunnel 103
22 urban 203"
echo '{"spec": {"residual_field": false}}' > "$work/no-residual.json"

# The flags of arm $1.
arm_flags() {
    case $1 in
        shipped) echo "--config $work/no-residual.json --ablation no-geometry" ;;
        paper) echo "" ;;
        no-geometry | no-occlusion | no-de) echo "--ablation $1" ;;
        no-residual) echo "--config $work/no-residual.json" ;;
        *) echo "unknown arm $1" >&2; exit 2 ;;
    esac
}

# Trains run $1 with flags $2 and seed $3 to $steps steps.
train() {
    local run=$1 flags=$2 seed=$3 resume=""
    if [ -f "$run/checkpoint.bin" ]; then
        resume="--resume"
    else
        rm -rf "$run" # stopped before its first checkpoint: start again
    fi
    # shellcheck disable=SC2086
    $DPVO train --data "$data" --sequences 10,11,20,21 --val-sequences 12,22 --preset tiny \
        --out "$run" --steps "$steps" --val-every 500 --checkpoint-every 250 --seed "$seed" \
        $flags $resume >> "$run.log" 2>&1 || { echo "training $run failed: $run.log" >&2; exit 1; }
}

for seed in $(seq 1 "$seeds"); do
    for arm in ${ARMS:-shipped paper no-geometry no-occlusion no-de no-residual}; do
        label="$arm-seed$seed"
        run="$work/runs/$label"
        image="$work/images/$label.dpvo"
        done_steps=$(python3 -c 'import json, sys; print(json.load(open(sys.argv[1]))["steps"])' "$run/summary.json" 2>/dev/null || echo 0)
        [ "$done_steps" -ge "$steps" ] || train "$run" "$(arm_flags $arm)" "$seed"
        if [ ! -f "$image" ]; then
            best="$run"
            [ -d "$run/best" ] && best="$run/best"
            $DPVO export --run "$best" --out "$image" --mirror-average --photometric-refine > "$run.export.log" 2>&1
        fi
        if [ ! -f "$work/eval/$label.md" ]; then
            bash "$HERE/heldout_eval.sh" "$image" "$work/eval" "$label" > "$work/eval/$label.md.tmp"
            mv "$work/eval/$label.md.tmp" "$work/eval/$label.md"
        fi
        echo "$label done"
    done
done
