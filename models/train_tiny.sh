#!/usr/bin/env bash
# How models/tiny.* were made (the data, the training run, the export).
# Run from an empty working directory; DPVO defaults to the repository's binary.
# Another draw of the recipe: SEED (default 1, the shipped model's) sets the
# training seed of both stages, and STAGE1_STEPS (e.g. 4513, what 88 minutes
# gave) replaces stage 1's wall-time budget with a step count, so that a draw
# does not depend on the machine's speed or load.
set -euo pipefail
HERE=$(cd "$(dirname "$0")" && pwd)
DPVO=${DPVO:-"cargo run --release -q -p dpvo-trainer --"}
SEED=${SEED:-1}
budget=(--minutes 88)
[ -n "${STAGE1_STEPS:-}" ] && budget=(--steps "$STAGE1_STEPS")
# Training and validation sequences (192x64, the tiny preset's resolution).
$DPVO synth --scene tunnel --frames 400 --seed 101 --out data --sequence 10
$DPVO synth --scene tunnel --frames 400 --seed 102 --out data --sequence 11
$DPVO synth --scene urban --frames 400 --seed 201 --movers 3 --out data --sequence 20
$DPVO synth --scene urban --frames 400 --seed 202 --movers 3 --out data --sequence 21
$DPVO synth --scene tunnel --frames 400 --seed 103 --out data --sequence 12
$DPVO synth --scene urban --frames 400 --seed 203 --movers 3 --out data --sequence 22
# 88 minutes of wall time on the project's 2-core machine: the default config
# (host-trainer/src/learn/train/config.rs) without PoseNet's residual field
# (tiny.recipe.json) and without the geometry-consistency term (the
# no-geometry ablation); the run's whole config is models/tiny.config.json.
$DPVO train --data data --sequences 10,11,20,21 --val-sequences 12,22 --preset tiny \
    --out tiny-run "${budget[@]}" --val-every 500 --checkpoint-every 250 \
    --config "$HERE/tiny.recipe.json" --ablation no-geometry --seed "$SEED"
# Stage 2, PoseNet only (DepthNet and its batch-norm statistics frozen, cycle
# terms off; half of the snippets have their source frames turned by up to 5
# degrees, and the rotation-equivariance term holds PoseNet to those turns):
# 1661 steps after stage 1's last, 870 s here.
steps=$(python3 -c 'import json; print(json.load(open("tiny-run/summary.json"))["steps"])')
$DPVO train --continue-from tiny-run --out tiny-stage2 --data data \
    --sequences 10,11,20,21 --val-sequences 12,22 \
    --config "$HERE/tiny.stage2.json" --seed "$SEED" --steps $((steps + 1661))
# Pose mirror-averaged (PoseNet on each snippet and on its mirror image), validated
# on six sequences: a continuation with no steps only validates. Its config is
# models/tiny.config.json; export sets the flash image's mirror-average flag from it.
$DPVO synth --scene tunnel --frames 400 --seed 104 --out data --sequence 13
$DPVO synth --scene tunnel --frames 400 --seed 105 --out data --sequence 14
$DPVO synth --scene urban --frames 400 --seed 204 --movers 3 --out data --sequence 23
$DPVO synth --scene urban --frames 400 --seed 205 --movers 3 --out data --sequence 24
echo '{"pose_mirror_average": true}' > mirror.json
$DPVO train --continue-from tiny-stage2 --out tiny-final --data data \
    --sequences 10,11,20,21 --val-sequences 12,13,14,22,23,24 \
    --config mirror.json --steps $((steps + 1661))
# The photometric refinement of each motion (core, at run time) is on; its
# settings were chosen on the validation sequences 12 and 22 with
#   cargo run --release -p dpvo-trainer --example align_sweep -- tiny.dpvo data 12 7,14,21,28,35
#   cargo run --release -p dpvo-trainer --example align_sweep -- tiny.dpvo data 22 25,50,75,100
# (docs/training.md, section "Photometric refinement"). The shipped image was
# made before the flag existed and then given it with
#   dpvo configure --flash tiny.dpvo --out tiny.dpvo --photometric-refine on
# which writes the same bytes as exporting with --photometric-refine.
$DPVO export --run tiny-final --out tiny.dpvo --onnx tiny.onnx --photometric-refine
# Held-out figures (seeds never seen in training, 300 frames each).
$DPVO synth --scene tunnel --frames 300 --seed 4242 --out heldout --sequence 30
$DPVO synth --scene urban --frames 300 --seed 4343 --movers 3 --out heldout --sequence 40
$DPVO run --flash tiny.dpvo --data heldout --sequence 30 --lengths 7,14,21,28,35 --out run30 --json
$DPVO run --flash tiny.dpvo --data heldout --sequence 40 --lengths 25,50,75,100 --out run40 --json
