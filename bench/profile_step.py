#!/usr/bin/env python3
"""Where `dpvo bench-train`'s step spends its time, by op class and phase.

Reads `perf script` output of a `perf record --call-graph dwarf` run of
`dpvo bench-train` and gives each sample to the op of the outermost frame
that names one (a convolution inside a DE module counts as a convolution;
allocation inside a convolution counts as the convolution); a sample in no
op counts as allocation or autodiff bookkeeping when a frame says so, as
element-wise otherwise (DE module when under its forward). Its phase is
backward when the stack passes through Burn's autodiff server, optimizer
when through `burn_optim`, forward otherwise. Only samples of the step count: those under
`compute_losses`, the backward or Adam (not the network forwards that
`dpvo bench-train` times alone, nor start-up).

    perf record -e cpu-clock -F 499 --call-graph dwarf,65528 -o step.data \\
        target/release/dpvo bench-train --threads 1 --steps 3 [--reference-ops]
    perf script -i step.data | python3 bench/profile_step.py

bench/README.md ("Training step") has the tables this printed.
"""

import collections
import re
import sys

# (class, pattern): the op classes, tried in order on each frame from the outermost in.
OPS = [
    ("convolution", re.compile(r"conv2d|conv_gemm|Conv2D|ConvBackward|conv_transpose|conv3d|im2col|conv_plane")),
    ("box mean (SSIM, blur): kernel", re.compile(r"flex_ops::box_mean::|BoxMeanBackward")),
    ("box mean (SSIM, blur): avg_pool2d", re.compile(r"avg_pool|AvgPool|box_mean_reference")),
    ("grid sampling: kernel", re.compile(r"flex_ops::grid_sample::|GridSampleBackward")),
    ("grid sampling: Burn composition", re.compile(r"grid_sample_reference|grid_sample_2d")),
    ("gather, scatter (the composed grid sampling's backward, others)", re.compile(r"gather|Gather|scatter")),
    ("batch norm", re.compile(r"batch_norm|BatchNorm")),
    ("max pooling", re.compile(r"max_pool|MaxPool")),
    ("matmul (DE MLPs, rotations)", re.compile(r"float_matmul|Matmul")),
]
# Outside every op: tried on each frame from the innermost out.
FALLBACK = [
    ("allocation, copies", re.compile(r"malloc|free|memset|memmove|memcpy|page_fault|clear_page|to_contiguous|copy_2d")),
    ("autodiff bookkeeping", re.compile(r"burn_autodiff::(runtime|graph|grads|checkpoint)|GraphLocator|Gradients")),
]
# A convolution's part, from any frame of its stack.
CONV_PARTS = [
    ("convolution: weight gradient", re.compile(r"conv_gemm::weight_grad|conv2d_weight_backward|conv2d_weight_grad")),
    ("convolution: input gradient", re.compile(r"conv_gemm::input_grad|conv_gemm::col2im|conv2d_x_backward|conv_transpose")),
]
BACKWARD = re.compile(r"AutodiffServer::backward|AutodiffClient>::backward")
OPTIMIZER = re.compile(r"burn_optim")
# The step itself: the loss forward, backward, Adam (not the forwards timed alone).
INSIDE = re.compile(r"compute_losses|AutodiffServer::backward|burn_optim")
DE = re.compile(r"DeModule::forward")


def samples(lines):
    frames = []
    for line in lines:
        line = line.rstrip("\n")
        if not line.strip():
            if frames:
                yield frames
            frames = []
        elif line.startswith("\t") or line.startswith(" "):
            parts = line.strip().split(" ", 1)
            frames.append(parts[1] if len(parts) > 1 else parts[0])
    if frames:
        yield frames


def first(classes, frames):
    """The first class whose pattern matches a frame, frames in the given order."""
    for f in frames:
        for name, pat in classes:
            if pat.search(f):
                return name
    return None


def main():
    total = 0
    by = collections.Counter()
    phases = collections.Counter()
    for frames in samples(sys.stdin):
        if not any(INSIDE.search(f) for f in frames):
            continue
        total += 1
        phase = "backward" if any(BACKWARD.search(f) for f in frames) else (
            "optimizer" if any(OPTIMIZER.search(f) for f in frames) else "forward")
        cls = first(OPS, reversed(frames)) or first(FALLBACK, frames) or "element-wise and other"
        if cls == "convolution":
            cls = first(CONV_PARTS, frames) or ("convolution: forward" if phase == "forward" else "convolution: other")
        if cls == "element-wise and other" and phase == "forward" and any(DE.search(f) for f in frames):
            cls = "DE modules (attention, element-wise)"
        by[(cls, phase)] += 1
        phases[phase] += 1
    if total == 0:
        sys.exit("profile_step.py: no sample inside the step (was the run recorded with --call-graph dwarf?)")
    names = sorted({c for c, _ in by}, key=lambda c: -sum(by[(c, p)] for p in phases))
    print("%d samples inside the step; forward %.1f %%, backward %.1f %%, optimizer %.1f %%" % (
        total, 100 * phases["forward"] / total, 100 * phases["backward"] / total, 100 * phases["optimizer"] / total))
    print()
    print("| op class | forward % | backward % | optimizer % | all % |")
    print("|---|---:|---:|---:|---:|")
    for c in names:
        f, b, o = (100 * by[(c, p)] / total for p in ("forward", "backward", "optimizer"))
        print("| %s | %.1f | %.1f | %.1f | %.1f |" % (c, f, b, o, f + b + o))


if __name__ == "__main__":
    main()
