#!/usr/bin/env bash
# The paper's ablation on this project's benchmark: six arms of stage-1
# training, one budget each, SEEDS seeds each, every run exported the way
# the shipped image is (mirror average and photometric refinement flags) and
# scored by bench/heldout_eval.sh on the short and long held-out sequences,
# with and without the refinement. Then
# `python3 bench/ablation_table.py WORK` prints the table.
#
#   bash bench/ablation.sh WORK [BUDGET] [SEEDS]
#
# BUDGET is each run's budget, the same for every arm: a number of training
# steps (default 2000: equal updates, whatever a step costs, immune to the
# machine's other load) or minutes of wall time with an m after it (e.g.
# 10m: equal compute, so that an arm whose step costs more gets fewer). Each
# run's steps and steps/s are in RUN/summary.json. SEEDS (default 2) is the
# seeds per arm (1, 2, ...), taken seed by seed so that every arm has one
# seed before any has two; SEED, if set, runs that seed alone (two
# invocations with SEED=1 and SEED=2 and THREADS=1 share a 2-core machine,
# one seed each). THREADS (default: all cores) is the training threads.
# Resumable: run the same command again; a finished run is skipped, an
# interrupted step-budget run resumes from its last checkpoint (an
# interrupted wall-budget run starts again), a scored one is not scored
# again. DPVO names the binary (default: the release build through cargo);
# ARMS, a space-separated list, runs only those arms.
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
budget=${2:-2000}
seeds=${3:-2}
# Validations (each a candidate for best/) every 500 steps and checkpoints
# every 250; a wall budget does not resume, and validates about five times
# (counted at 0.8 steps/s, one training thread at tiny, below every arm's
# rate) with a checkpoint at each.
case $budget in
    *m)
        stop="--minutes ${budget%m}" resumable=no
        val_every=$(python3 -c 'import sys; print(max(50, round(float(sys.argv[1]) * 60 * 0.8 / 5 / 50) * 50))' "${budget%m}")
        checkpoint_every=$val_every
        ;;
    *) stop="--steps $budget" resumable=yes val_every=500 checkpoint_every=250 ;;
esac
[ -n "${THREADS:-}" ] && export RAYON_NUM_THREADS=$THREADS
HERE=$(cd "$(dirname "$0")" && pwd)
REPO=$(cd "$HERE/.." && pwd)
DPVO=${DPVO:-"cargo run --release -q --manifest-path $REPO/Cargo.toml -p dpvo-trainer --"}
mkdir -p "$work/runs" "$work/images" "$work/eval"
data="$work/data"
# The shipped recipe's training and validation sequences (models/train_tiny.sh),
# made once, under a lock for invocations that run side by side.
exec 9> "$work/.data.lock"
flock 9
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
flock -u 9
# The shipped stage 1's overlay, whose one key turns the residual field off.
no_residual="$REPO/models/tiny.recipe.json"

# The flags of arm $1.
arm_flags() {
    case $1 in
        shipped) echo "--config $no_residual --ablation no-geometry" ;;
        paper) echo "" ;;
        no-geometry | no-occlusion | no-de) echo "--ablation $1" ;;
        no-residual) echo "--config $no_residual" ;;
        *) echo "unknown arm $1" >&2; exit 2 ;;
    esac
}

# Trains run $1 with flags $2 and seed $3 for the budget.
train() {
    local run=$1 flags=$2 seed=$3 resume=""
    if [ -f "$run/checkpoint.bin" ] && [ $resumable = yes ]; then
        resume="--resume"
    else
        rm -rf "$run" # new, or stopped where it cannot resume: start again
    fi
    # shellcheck disable=SC2086
    $DPVO train --data "$data" --sequences 10,11,20,21 --val-sequences 12,22 --preset tiny \
        --out "$run" $stop --val-every "$val_every" --checkpoint-every "$checkpoint_every" --seed "$seed" \
        $flags $resume >> "$run.log" 2>&1 || { echo "training $run failed: $run.log" >&2; exit 1; }
}

for seed in ${SEED:-$(seq 1 "$seeds")}; do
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
