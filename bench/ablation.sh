#!/usr/bin/env bash
# The paper's ablation on this project's benchmark: six arms of stage-1
# training, one wall budget each, SEEDS seeds each, every run exported the
# way the shipped image is (mirror average and photometric refinement flags)
# and scored by bench/heldout_eval.sh on the short and long held-out
# sequences, with and without the refinement. Then
# `python3 bench/ablation_table.py WORK` prints the table.
#
#   bash bench/ablation.sh WORK [MINUTES] [SEEDS]
#
# MINUTES (default 60) is each run's training wall time; SEEDS (default 2)
# the seeds per arm (1, 2, ...), taken seed by seed so that every arm has
# one seed before any has two. Resumable: run the same command again; a
# finished run (summary.json) is skipped, an interrupted one resumes for the
# minutes it has left (counted to the minute in RUN.elapsed), a scored one is
# not scored again. DPVO names the binary (default: the release build
# through cargo); ARMS, a space-separated list, runs only those arms.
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
minutes=${2:-60}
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

# Trains run $1 with flags $2 until it has had $minutes minutes.
train() {
    local run=$1 flags=$2 seed=$3 elapsed left resume=""
    elapsed=$(cat "$run.elapsed" 2>/dev/null || echo 0)
    left=$(python3 -c "print(max(0.1, $minutes - $elapsed / 60))")
    if [ -f "$run/checkpoint.bin" ]; then
        resume="--resume"
    else
        rm -rf "$run" "$run.elapsed" # killed before its first checkpoint: start again
        elapsed=0
        left=$minutes
    fi
    # Counts this run's training minutes while this script lives.
    (while sleep 60 && kill -0 $$ 2>/dev/null; do echo $(($(cat "$run.elapsed" 2>/dev/null || echo 0) + 60)) > "$run.elapsed"; done) &
    local ticker=$!
    # shellcheck disable=SC2086
    $DPVO train --data "$data" --sequences 10,11,20,21 --val-sequences 12,22 --preset tiny \
        --out "$run" --minutes "$left" --val-every 500 --checkpoint-every 250 --seed "$seed" \
        $flags $resume > "$run.log" 2>&1 || { kill $ticker; echo "training $run failed: $run.log" >&2; exit 1; }
    kill $ticker
}

for seed in $(seq 1 "$seeds"); do
    for arm in ${ARMS:-shipped paper no-geometry no-occlusion no-de no-residual}; do
        label="$arm-seed$seed"
        run="$work/runs/$label"
        image="$work/images/$label.dpvo"
        [ -f "$run/summary.json" ] || train "$run" "$(arm_flags $arm)" "$seed"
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
