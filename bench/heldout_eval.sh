#!/usr/bin/env bash
# Held-out figures of a flash image: `dpvo run` on unseen synthetic sequences,
# with the image as it is and with the photometric refinement off (PoseNet
# alone). Prints one table row per sequence and mode.
#
#   bash bench/heldout_eval.sh IMAGE.dpvo WORKDIR [LABEL]
#
# WORKDIR gets the sequences (made once) and the runs: 300 frames of tunnel
# seeds 4242, 5001-5003 and urban seeds 4343, 6001-6003 (3 moving cars), and
# the long ones, 2000 frames of tunnel seed 7001 and urban seed 8001, on
# segments of 100-800 m. DPVO names the binary (default: the release build
# through cargo). LABEL names the runs (default: the image's file name).
# SET=validation scores the recipe's six validation sequences instead (12-14
# tunnel, 22-24 urban, 400 frames, seeds as in models/train_tiny.sh): the
# selection figure of the pipeline as shipped, refinement included.
set -euo pipefail
img=$1
work=$2
label=${3:-$(basename "$img" .dpvo)}
DPVO=${DPVO:-"cargo run --release -q -p dpvo-trainer --"}
mkdir -p "$work"
data="$work/data"
# sequence number, scene, seed, frames, segment lengths (m)
if [ "${SET:-heldout}" = validation ]; then
    seqs="12 tunnel 103 400 7,14,21,28,35
13 tunnel 104 400 7,14,21,28,35
14 tunnel 105 400 7,14,21,28,35
22 urban 203 400 25,50,75,100
23 urban 204 400 25,50,75,100
24 urban 205 400 25,50,75,100"
else
    seqs="30 tunnel 4242 300 7,14,21,28,35
51 tunnel 5001 300 7,14,21,28,35
52 tunnel 5002 300 7,14,21,28,35
53 tunnel 5003 300 7,14,21,28,35
40 urban 4343 300 25,50,75,100
61 urban 6001 300 25,50,75,100
62 urban 6002 300 25,50,75,100
63 urban 6003 300 25,50,75,100
70 tunnel 7001 2000 100,200,300,400,500,600,700,800
80 urban 8001 2000 100,200,300,400,500,600,700,800"
fi
# Made once, under a lock for invocations that run side by side.
exec 9> "$work/.data.lock"
flock 9
while read -r nn scene seed frames lengths; do
    if [ ! -f "$data/poses/$nn.txt" ]; then
        movers=""
        [ "$scene" = urban ] && movers="--movers 3"
        # shellcheck disable=SC2086
        $DPVO synth --scene "$scene" --frames "$frames" --seed "$seed" $movers --out "$data" --sequence "$nn" >/dev/null 2>&1
    fi
done <<< "$seqs"
flock -u 9
alone="$work/$label.posenet-alone.dpvo"
$DPVO configure --flash "$img" --out "$alone" --photometric-refine off >/dev/null 2>&1
echo "| sequence | scene | seed | frames | mode | depth AbsRel | t_err % | r_err °/100 m | ATE m | scale drift %/100 m | scale spread % |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
while read -r nn scene seed frames lengths; do
    for mode in image posenet-alone; do
        flash=$img
        [ "$mode" = posenet-alone ] && flash=$alone
        out="$work/run-$label-$mode-$nn"
        $DPVO run --flash "$flash" --data "$data" --sequence "$nn" --lengths "$lengths" --out "$out" --json 2>/dev/null |
            python3 -c '
import json, sys
r = json.load(sys.stdin)
o, d = r["odometry"], r["depth"]
f = lambda v, p: "-" if v is None else "%.*f" % (p, v)
print("| %s | %s | %s | %s | %s | %.3f | %.2f | %.1f | %.2f | %s | %s |" % (*sys.argv[1:6],
      d["abs_rel"], o["t_err_pct"], o["r_err_deg_per_100m"], o["ate_rmse_m"],
      f(o["scale_drift_pct_per_100m"], 2), f(o["scale_spread_pct"], 1)))' "$nn" "$scene" "$seed" "$frames" "$mode"
    done
done <<< "$seqs"
