"""Frame-to-frame scale of a run's translation: python3 bench/step_scale.py DATA RUN...

RUN is a `dpvo run` directory whose name ends in its sequence number (as
bench/heldout_eval.sh names them, WORK/run-LABEL-MODE-NN); DATA holds the
ground truth DATA/poses/NN.txt (heldout_eval.sh's WORK/data). Both are KITTI
pose files, camera-to-world 3x4 rows. For every step k → k+1 the step's scale
is |c_est(k+1) − c_est(k)| / |c_gt(k+1) − c_gt(k)|, c the camera centre.
Prints, per run, the scale's coefficient of variation over the run and the mean
|log| change from one step to the next, both in %, beside the ground truth's own
mean |log| change of step length (how much the camera's speed really changes),
and the steps that go backwards (negative z in the previous camera's frame), the
run's and the ground truth's; with several runs, the mean of the frame-to-frame
change over them. The segment errors and the 10 m scale spread of `dpvo run`
average these steps; this shows how fast the scale wanders underneath (compare
`bench/depth_scale.py` for DepthNet's). Needs `pip install numpy`.
"""
import os
import re
import sys

import numpy as np


def poses(path):
    rows = np.loadtxt(path, ndmin=2)
    if rows.shape[1] != 12:
        sys.exit(f"{path}: {rows.shape[1]} values a line, a KITTI pose file has 12")
    return rows.reshape(-1, 3, 4)


def steps(p):
    """(step lengths, backward-step count) of camera-to-world poses `p`."""
    d = np.diff(p[:, :, 3], axis=0)
    forward = np.einsum("kij,ki->kj", p[:-1, :, :3], d)[:, 2]
    return np.linalg.norm(d, axis=1), int((forward < 0).sum())


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    data, changes = sys.argv[1], []
    for run in sys.argv[2:]:
        seq = re.search(r"(\d+)$", os.path.basename(os.path.normpath(run)))
        if not seq:
            sys.exit(f"{run}: the name does not end in a sequence number")
        gt_path = os.path.join(data, "poses", f"{seq[1]}.txt")
        gt, est = poses(gt_path), poses(os.path.join(run, "poses.txt"))
        if len(est) != len(gt):
            sys.exit(f"{run}/poses.txt: {len(est)} poses, {gt_path} has {len(gt)}")
        (true_steps, true_back), (est_steps, est_back) = steps(gt), steps(est)
        keep = (true_steps > 1e-6) & (est_steps > 1e-9)
        s, t = est_steps[keep] / true_steps[keep], true_steps[keep]
        wander = np.abs(np.diff(np.log(s))).mean()
        speed = np.abs(np.diff(np.log(t))).mean()
        changes.append(wander)
        print(
            f"{run}: {len(s)} steps, scale CV {100 * s.std() / s.mean():.1f} %, "
            f"frame-to-frame {100 * wander:.1f} % (true speed {100 * speed:.1f} %), "
            f"backward {est_back} (true {true_back})"
        )
    if len(changes) > 1:
        print(f"mean frame-to-frame over {len(changes)} runs: {100 * np.mean(changes):.1f} %")


if __name__ == "__main__":
    main()
