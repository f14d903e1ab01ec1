"""Frame-to-frame scale of a run's depth: python3 bench/depth_scale.py RUN GT_DEPTH_DIR

For every frame of `dpvo run`'s RUN/depth/%06d.png (network units x 256) and
the ground truth GT_DEPTH_DIR/%06d.png (metres x 256, resized to the network's
resolution, nearest pixel), the frame's scale is median(ground truth) /
median(prediction) over pixels where both are positive. Prints the scale's
coefficient of variation over the run and the mean |log| change from one frame
to the next, both in %: how far DepthNet's per-image median scaling, which
AbsRel applies, hides a scale that wanders. Needs `pip install numpy pillow`.
"""
import os
import sys

import numpy as np
from PIL import Image


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    run, gt_dir = sys.argv[1], sys.argv[2]
    names = sorted(n for n in os.listdir(os.path.join(run, "depth")) if n.endswith(".png"))
    if not names:
        sys.exit(f"{run}/depth: no frames")
    scales = []
    for n in names:
        pred = Image.open(os.path.join(run, "depth", n))
        gt = Image.open(os.path.join(gt_dir, n))
        if gt.size != pred.size:
            gt = gt.resize(pred.size, Image.NEAREST)
        p, g = np.asarray(pred, dtype=np.float64), np.asarray(gt, dtype=np.float64)
        valid = (g > 0) & (p > 0)
        if not valid.any():
            sys.exit(f"{n}: no pixel with both depths positive")
        scales.append(np.median(g[valid]) / np.median(p[valid]))
    s = np.array(scales)
    step = np.abs(np.diff(np.log(s)))
    print(f"{run}: {len(s)} frames, scale CV {100 * s.std() / s.mean():.1f} %, frame-to-frame {100 * step.mean():.2f} %")


if __name__ == "__main__":
    main()
