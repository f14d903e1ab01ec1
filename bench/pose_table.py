"""Pose figures of candidate models: python3 bench/pose_table.py DIR [LABEL...]

For each LABEL (default: every LABEL with one of the files below), one row:
- PoseNet's mirror-averaged validation: t_err % on each of the six validation
  sequences (12-14 tunnel, 22-24 urban) and their mean, from the last step's
  rows of DIR/LABEL.mirror.val.csv (the validation log of a no-step
  continuation with {"pose_mirror_average": true}, as models/train_tiny.sh
  writes it);
- where DIR/LABEL.validation.md exists (`SET=validation bash
  bench/heldout_eval.sh`), the mean t_err % of the image as exported,
  refinement included, on the same six sequences: the figure of what ships,
  and the selection figure; and over the three validation tunnels, the mean
  t_err % and scale spread % of PoseNet alone, and the refined t_err %;
- where DIR/LABEL.heldout.md exists (bench/heldout_eval.sh's table), the mean
  t_err % over the four 300-frame unseen sequences of each scene, PoseNet alone
  and refined (the image as exported), and the 2000-frame sequences, refined.
Rows are sorted by the image's validation mean, then PoseNet's, best first
(rows without one last); the last row is constant velocity on the same sequences (the logs'
cv_t_err_pct). Every figure is lower-is-better; a missing one is blank.
"""
import csv
import os
import sys
from statistics import mean

VALIDATION = ["12", "13", "14", "22", "23", "24"]
SCENES = ["tunnel", "urban"]


def validation(path, column="t_err_pct"):
    """{sequence: figure in `column`} of the last step in a validation log.

    A continuation's log repeats the last step: stage 2's own rows for 12 and 22,
    then the continuation's six; the later row of a sequence wins.
    """
    with open(path) as f:
        rows = list(csv.DictReader(f))
    last = max(int(r["step"]) for r in rows)
    found = {r["sequence"]: float(r[column]) for r in rows if int(r["step"]) == last}
    missing = [s for s in VALIDATION if s not in found]
    if missing:
        sys.exit(f"{path}: step {last} has no row for sequence(s) {', '.join(missing)}")
    return found


T_ERR, SCALE_SPREAD = 6, 10


def heldout(path, column=T_ERR):
    """{(scene, mode, frames): [figure]} from a heldout_eval.sh table: t_err %
    or, with column=SCALE_SPREAD, the scale spread %."""
    found = {}
    with open(path) as f:
        for line in f:
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if len(cells) <= column or not cells[0].isdigit():
                continue
            scene, frames, mode = cells[1], int(cells[3]), cells[4]
            found.setdefault((scene, mode, frames), []).append(float(cells[column]))
    return found


SUFFIXES = [".mirror.val.csv", ".validation.md", ".heldout.md"]


def row(directory, label):
    """((image's validation mean, PoseNet's), the row as strings); inf where missing."""
    csv_path = os.path.join(directory, f"{label}.mirror.val.csv")
    if os.path.isfile(csv_path):
        val = validation(csv_path)
        posenet = mean(val.values())
        cells = [label] + [f"{val[s]:.1f}" for s in VALIDATION] + [f"**{posenet:.1f}**"]
    else:
        posenet = float("inf")
        cells = [label] + [""] * (len(VALIDATION) + 1)
    md = os.path.join(directory, f"{label}.validation.md")
    if os.path.isfile(md):
        h = heldout(md)
        image = mean(h["tunnel", "image", 400] + h["urban", "image", 400])
        spread = heldout(md, SCALE_SPREAD)["tunnel", "posenet-alone", 400]
        alone = h["tunnel", "posenet-alone", 400]
        cells += [f"**{image:.1f}**", f"{mean(alone):.1f} / {mean(spread):.1f} → {mean(h['tunnel', 'image', 400]):.1f}"]
    else:
        image = float("inf")
        cells += ["", ""]
    md = os.path.join(directory, f"{label}.heldout.md")
    if os.path.isfile(md):
        h = heldout(md)
        for mode in ("posenet-alone", "image"):
            cells += [f"{mean(h[scene, mode, 300]):.1f}" for scene in SCENES]
        cells.append(" / ".join(f"{mean(h[scene, 'image', 2000]):.1f}" for scene in SCENES))
    else:
        cells += [""] * 5
    return (image, posenet), cells


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    directory = sys.argv[1]
    found = {n[: -len(x)] for n in os.listdir(directory) for x in SUFFIXES if n.endswith(x)}
    labels = sys.argv[2:] or sorted(found)
    if not labels:
        sys.exit(f"{directory}: no LABEL{', LABEL'.join(SUFFIXES)}")
    head = ["candidate"] + [f"val {s}" for s in VALIDATION] + ["PoseNet val mean", "image val mean"]
    head += ["val tunnels: alone t_err / scale spread → refined t_err"]
    head += ["unseen tunnels, alone", "unseen streets, alone", "unseen tunnels, refined", "unseen streets, refined"]
    head += ["2000-frame tunnel / street, refined"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for _, cells in sorted(row(directory, label) for label in labels):
        print("| " + " | ".join(cells) + " |")
    logs = [os.path.join(directory, f"{l}.mirror.val.csv") for l in labels]
    logs = [p for p in logs if os.path.isfile(p)]
    if logs:
        cv = validation(logs[0], "cv_t_err_pct")
        cells = ["constant velocity"] + [f"{cv[s]:.1f}" for s in VALIDATION] + [f"{mean(cv.values()):.1f}"] + [""] * 7
        print("| " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
