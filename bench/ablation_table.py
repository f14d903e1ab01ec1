"""The ablation table from bench/ablation.sh's runs: python3 bench/ablation_table.py WORK

One row per arm: the steps of its runs, the step of the checkpoint exported
(RUN/best/, the best validation depth) and their training speed in steps/s
(from WORK/runs/LABEL/summary.json, the speed of each run's last invocation:
a run that shared the machine shows it here), then the mean over its seeds of each figure and, in brackets, the
seed-to-seed spread (max - min). Figures, from WORK/eval/run-LABEL-MODE-NN/report.json:
short tunnel / street = the mean over the four 300-frame held-out sequences
of each scene (tunnel 30, 51-53; street 40, 61-63); long = the 2000-frame
sequences (tunnel 70, street 80); "refined" is the image as exported (the
photometric refinement on), "alone" PoseNet alone; scale drift is its size
(a drift of either sign is a scale that does not persist), spread the
window-to-window wander (docs/design.md, odometry metrics). Every figure is
lower-is-better. Below the table, every difference from the paper arm (the
paper's ablation removes one piece from it; the shipped arm two) larger than
both arms' seed spreads (max - min, arms with two seeds or more), and whether
the arm is better or worse for it; then the same against the shipped arm,
the recipe the table has to support.
"""
import json
import os
import re
import sys
from statistics import mean

ARMS = ["shipped", "paper", "no-geometry", "no-occlusion", "no-de", "no-residual"]
SHORT = {"tunnel": ["30", "51", "52", "53"], "street": ["40", "61", "62", "63"]}
LONG = {"tunnel": "70", "street": "80"}
# (column, how to get it from one seed's reports, digits)
FIGURES = [
    ("AbsRel tunnel", lambda r: mean(r["image", s]["depth"]["abs_rel"] for s in SHORT["tunnel"]), 3),
    ("AbsRel street", lambda r: mean(r["image", s]["depth"]["abs_rel"] for s in SHORT["street"]), 3),
    ("t_err % tunnel, refined", lambda r: mean(r["image", s]["odometry"]["t_err_pct"] for s in SHORT["tunnel"]), 1),
    ("t_err % street, refined", lambda r: mean(r["image", s]["odometry"]["t_err_pct"] for s in SHORT["street"]), 1),
    ("t_err % tunnel, alone", lambda r: mean(r["posenet-alone", s]["odometry"]["t_err_pct"] for s in SHORT["tunnel"]), 1),
    ("t_err % street, alone", lambda r: mean(r["posenet-alone", s]["odometry"]["t_err_pct"] for s in SHORT["street"]), 1),
    ("long t_err % tunnel / street", lambda r: long_figure(r, lambda o: o["t_err_pct"]), 1),
    ("long scale drift, size, %/100 m tunnel / street", lambda r: long_figure(r, lambda o: abs(o["scale_drift_pct_per_100m"])), 2),
    ("long scale spread % tunnel / street", lambda r: long_figure(r, lambda o: o["scale_spread_pct"]), 1),
]


def long_figure(r, get):
    """(tunnel, street) of `get` on the refined image's long-sequence odometry."""
    return tuple(get(r["image", LONG[scene]]["odometry"]) for scene in ("tunnel", "street"))


def reports(work):
    """{(arm, seed): {(mode, sequence): report}} for every complete run."""
    found = {}
    pattern = re.compile(r"run-(?P<arm>[a-z-]+)-seed(?P<seed>\d+)-(?P<mode>image|posenet-alone)-(?P<nn>\d+)$")
    for name in os.listdir(os.path.join(work, "eval")):
        m = pattern.match(name)
        path = os.path.join(work, "eval", name, "report.json")
        if m and os.path.isfile(path):
            with open(path) as f:
                found.setdefault((m["arm"], int(m["seed"])), {})[m["mode"], m["nn"]] = json.load(f)
    need = {(mode, s) for mode in ("image", "posenet-alone") for s in SHORT["tunnel"] + SHORT["street"]} | {("image", s) for s in LONG.values()}
    return {k: v for k, v in found.items() if need <= v.keys()}


def summary(values, digits):
    """'mean (spread)' of one figure over seeds; pairs are written 'a / b'."""
    if isinstance(values[0], tuple):
        return " / ".join(summary([v[i] for v in values], digits) for i in range(len(values[0])))
    m = mean(values)
    spread = max(values) - min(values) if len(values) > 1 else None
    return f"{m:.{digits}f}" + ("" if spread is None else f" ({spread:.{digits}f})")


def main(work):
    runs = reports(work)
    per_arm = {arm: [runs[k] for k in sorted(runs) if k[0] == arm] for arm in ARMS}
    print("| arm | seeds | steps | exported step | steps/s | " + " | ".join(name for name, _, _ in FIGURES) + " |")
    print("|---|---:|---:|---:|---:|" + "---:|" * len(FIGURES))
    for arm, seeds in per_arm.items():
        if seeds:
            steps, speeds, exported = [], [], []
            for arm_, seed in sorted(k for k in runs if k[0] == arm):
                run = os.path.join(work, "runs", f"{arm_}-seed{seed}")
                with open(os.path.join(run, "summary.json")) as f:
                    s = json.load(f)
                steps.append(str(s["steps"]))
                speeds.append(f"{s['steps_per_s']:.2f}")
                best = os.path.join(run, "best", "best.json")
                if os.path.isfile(best):
                    with open(best) as f:
                        exported.append(str(json.load(f)["step"]))
                else:
                    exported.append(str(s["steps"]))
            cells = [summary([get(r) for r in seeds], digits) for _, get, digits in FIGURES]
            print(f"| {arm} | {len(seeds)} | {', '.join(steps)} | {', '.join(exported)} | {', '.join(speeds)} | " + " | ".join(cells) + " |")
    for reference in ("paper", "shipped"):
        print()
        for line in beyond_spread(per_arm, reference):
            print(line)


def beyond_spread(per_arm, reference):
    """Every difference of an arm from arm `reference` larger than both arms'
    seed spreads (arms with two seeds or more), with better or worse."""
    base = per_arm[reference]
    if len(base) < 2:
        return
    for arm, seeds in per_arm.items():
        if arm == reference or len(seeds) < 2:
            continue
        for name, get, digits in FIGURES:
            a, b = [get(r) for r in seeds], [get(r) for r in base]
            parts = list(zip(*a)) if isinstance(a[0], tuple) else [a]
            base_parts = list(zip(*b)) if isinstance(b[0], tuple) else [b]
            for i, (x, y) in enumerate(zip(parts, base_parts)):
                diff = mean(x) - mean(y)
                if abs(diff) > max(max(x) - min(x), max(y) - min(y)):
                    part = "" if len(parts) == 1 else [" (tunnel)", " (street)"][i]
                    verdict = "worse" if diff > 0 else "better"
                    yield f"- {arm}: {name}{part} {diff:+.{digits}f} against {reference}, {verdict}, beyond the seed spread"


if __name__ == "__main__":
    main(sys.argv[1])
