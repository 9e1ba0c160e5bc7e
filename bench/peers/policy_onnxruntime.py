#!/usr/bin/env python3
"""onnxruntime's inference time on a policy file, the peer of `mrta policy bench --policy FILE`.

    python3 bench/peers/policy_onnxruntime.py policies/bigcam-ppo-50x6.onnx [--tasks 50] [--robots 6] [--reps 300]

Needs python3 with numpy and onnxruntime (`pip install numpy onnxruntime`). One thread (as a
robot-node's tract), every graph optimisation on. The inputs follow the policy contract
(docs/policy-contract.md): f32 tensors, batch 1, every task and robot row present (masks 1),
features drawn uniformly from [0, 1) with a fixed seed; a dynamic dimension takes --tasks or
--robots. Prints the median over --reps runs after 20 warm-up runs.
"""
import argparse
import statistics
import sys
import time

import numpy as np
import onnxruntime as ort


def shape_of(name, shape, tasks, robots):
    """The concrete shape of input `name`: fixed dims as the file says, dynamic ones from the
    sizes (T for task rows, R for robot rows, T + 1 for the action mask)."""
    out = []
    for k, d in enumerate(shape):
        if isinstance(d, int) and d > 0:
            out.append(d)
        elif k == 0:
            out.append(1)
        elif name == "action_mask":
            out.append(tasks + 1)
        elif name.startswith("robot") or (name.startswith("weight") and k == 1):
            out.append(robots)
        else:
            out.append(tasks)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("file")
    ap.add_argument("--tasks", type=int, default=50)
    ap.add_argument("--robots", type=int, default=6)
    ap.add_argument("--reps", type=int, default=300)
    args = ap.parse_args()
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    try:
        sess = ort.InferenceSession(args.file, opts, providers=["CPUExecutionProvider"])
    except Exception as e:  # the file's own error, named
        sys.exit(f"{args.file}: onnxruntime cannot load it: {e}")
    rng = np.random.default_rng(0)
    feed = {}
    for i in sess.get_inputs():
        shape = shape_of(i.name, i.shape, args.tasks, args.robots)
        if i.name.endswith("mask"):
            feed[i.name] = np.ones(shape, dtype=np.float32)
        else:
            feed[i.name] = rng.random(shape, dtype=np.float32)
    for _ in range(20):
        sess.run(None, feed)
    times = []
    for _ in range(args.reps):
        t = time.perf_counter()
        sess.run(None, feed)
        times.append(time.perf_counter() - t)
    print(f"policy file {args.file}")
    print(f"onnxruntime {ort.__version__}, 1 thread, {args.tasks} x {args.robots}, {args.reps} runs")
    print(f"inference median {statistics.median(times) * 1e3:.3f} ms")


if __name__ == "__main__":
    main()
