#!/usr/bin/env python3
"""Times ONNX Runtime (CPU) on the networks `dpvo bench --onnx-dir DIR` wrote.

    pip install onnxruntime numpy
    python3 bench/onnxruntime_bench.py --onnx-dir DIR --threads T [--frames N] [--profile K]

One frame = DepthNet (DIR/depth.onnx) + PoseNet (DIR/pose.onnx, every output,
residual field included), as `dpvo bench` counts it. Inputs are random f32
images in [0, 1] of each model's input shape (batch 1). The session uses
intra-op threads = T, one inter-op thread, sequential execution and every graph
optimisation. One warm-up run, then the median of N timed frames (default 5).

Prints exactly one JSON object on stdout:
  {"ort_ms_per_frame": ..., "ort_depth_ms": ..., "ort_pose_ms": ...,
   "threads": T, "frames": N, "onnxruntime": "<version>"}
With --profile K, ONNX Runtime's own profiler also runs (one more session per
network, the same frames) and "nodes" lists its K slowest nodes of each
network: {"net", "node", "ms"} with ms the median per frame.
"""

import argparse
import json
import os
import statistics
import sys
import time


def session(path, threads, profile=False):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.enable_profiling = profile
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(path, sess_options=so, providers=["CPUExecutionProvider"])


def feed(sess, rng):
    import numpy as np

    inp = sess.get_inputs()[0]
    # The batch dimension is symbolic ("N"): batch 1.
    shape = [d if isinstance(d, int) and d > 0 else 1 for d in inp.shape]
    return {inp.name: rng.random(shape, dtype=np.float32)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--onnx-dir", required=True, help="directory with depth.onnx and pose.onnx (dpvo bench --onnx-dir)")
    ap.add_argument("--threads", type=int, default=1, help="intra-op threads (default 1)")
    ap.add_argument("--frames", type=int, default=5, help="timed frames, median (default 5)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--profile", type=int, default=0, metavar="K", help="also list the K slowest nodes per network (ONNX Runtime's profiler)")
    a = ap.parse_args()
    if a.threads < 1 or a.frames < 1:
        print("onnxruntime_bench.py: --threads and --frames must be at least 1", file=sys.stderr)
        return 2
    paths = [os.path.join(a.onnx_dir, f) for f in ("depth.onnx", "pose.onnx")]
    for p in paths:
        if not os.path.isfile(p):
            print(f"onnxruntime_bench.py: {p}: no such file (run dpvo bench --onnx-dir {a.onnx_dir})", file=sys.stderr)
            return 2
    try:
        import numpy as np
        import onnxruntime as ort
    except ImportError as e:
        print(f"onnxruntime_bench.py: {e}; pip install onnxruntime numpy", file=sys.stderr)
        return 2

    rng = np.random.default_rng(a.seed)
    depth, pose = (session(p, a.threads) for p in paths)
    fd, fp = feed(depth, rng), feed(pose, rng)
    dms, pms, fms = [], [], []
    for run in range(a.frames + 1):  # run 0 warms up
        t = time.perf_counter()
        depth.run(None, fd)
        d = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        pose.run(None, fp)
        p = (time.perf_counter() - t) * 1e3
        if run > 0:
            dms.append(d)
            pms.append(p)
            fms.append(d + p)
    nodes = []
    if a.profile > 0:
        for net, path, f in (("depth", paths[0], fd), ("pose", paths[1], fp)):
            nodes += profile_nodes(net, session(path, a.threads, profile=True), f, a.frames, a.profile)
    print(json.dumps({
        "nodes": nodes,
        "ort_ms_per_frame": statistics.median(fms),
        "ort_depth_ms": statistics.median(dms),
        "ort_pose_ms": statistics.median(pms),
        "threads": a.threads,
        "frames": a.frames,
        "onnxruntime": ort.__version__,
    }))
    return 0


def profile_nodes(net, sess, feeds, frames, k):
    """The k slowest nodes of `sess` over `frames` runs after a warm-up, median ms per frame."""
    for _ in range(frames + 1):
        sess.run(None, feeds)
    trace = sess.end_profiling()
    try:
        with open(trace) as f:
            events = json.load(f)
    finally:
        os.remove(trace)
    per_node = {}
    for e in events:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            per_node.setdefault(e["name"][: -len("_kernel_time")], []).append(e["dur"] / 1e3)
    # The warm-up run is the first event of each node.
    rows = [(statistics.median(v[1:] or v), name) for name, v in per_node.items()]
    rows.sort(reverse=True)
    return [{"net": net, "node": name, "ms": ms} for ms, name in rows[:k]]


if __name__ == "__main__":
    sys.exit(main())
