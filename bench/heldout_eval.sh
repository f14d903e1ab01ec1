#!/usr/bin/env bash
# Held-out figures of a flash image: `dpvo run` on unseen synthetic sequences
# (300 frames each), with the image as it is and with the photometric
# refinement off (PoseNet alone). Prints one table row per sequence and mode.
#
#   bash bench/heldout_eval.sh IMAGE.dpvo WORKDIR
#
# WORKDIR gets the sequences (made once: tunnel seeds 4242, 5001-5003;
# urban seeds 4343, 6001-6003, 3 moving cars) and the runs. DPVO names the
# binary (default: the release build through cargo).
set -euo pipefail
img=$1
work=$2
DPVO=${DPVO:-"cargo run --release -q -p dpvo-trainer --"}
mkdir -p "$work"
data="$work/data"
# sequence number, scene, seed
seqs="30 tunnel 4242
51 tunnel 5001
52 tunnel 5002
53 tunnel 5003
40 urban 4343
61 urban 6001
62 urban 6002
63 urban 6003"
while read -r nn scene seed; do
    if [ ! -f "$data/poses/$nn.txt" ]; then
        movers=""
        [ "$scene" = urban ] && movers="--movers 3"
        # shellcheck disable=SC2086
        $DPVO synth --scene "$scene" --frames 300 --seed "$seed" $movers --out "$data" --sequence "$nn" >/dev/null 2>&1
    fi
done <<< "$seqs"
alone="$work/$(basename "$img" .dpvo).posenet-alone.dpvo"
$DPVO configure --flash "$img" --out "$alone" --photometric-refine off >/dev/null 2>&1
echo "| sequence | scene | seed | mode | depth AbsRel | t_err % | r_err °/100 m | ATE |"
echo "|---|---|---|---|---|---|---|---|"
while read -r nn scene seed; do
    lengths="25,50,75,100"
    [ "$scene" = tunnel ] && lengths="7,14,21,28,35"
    for mode in image posenet-alone; do
        flash=$img
        [ "$mode" = posenet-alone ] && flash=$alone
        out="$work/run-$(basename "$img" .dpvo)-$mode-$nn"
        $DPVO run --flash "$flash" --data "$data" --sequence "$nn" --lengths "$lengths" --out "$out" --json 2>/dev/null |
            python3 -c '
import json, sys
r = json.load(sys.stdin)
o, d = r["odometry"], r["depth"]
print("| %s | %s | %s | %s | %.3f | %.2f | %.1f | %.2f |" % (sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4],
      d["abs_rel"], o["t_err_pct"], o["r_err_deg_per_100m"], o["ate_rmse_m"]))' "$nn" "$scene" "$seed" "$mode"
    done
done <<< "$seqs"
