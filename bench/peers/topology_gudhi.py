#!/usr/bin/env python3
"""The topological task graph with gudhi + POT (the operator of docs/policy-contract.md, as
common/tests/fixtures/td/make_fixtures.py computes it), timed on capamtd-like tasks: the peer
of `mrta bench topology` / `cargo run --release -p mrta-common --example topology`.

    /tmp/tda/bin/python bench/peers/topology_gudhi.py 50,100,250 3
"""
import sys
import time

sys.path.insert(0, "common/tests/fixtures/td")
from make_fixtures import operator, tasks  # noqa: E402

sizes = [int(s) for s in (sys.argv[1] if len(sys.argv) > 1 else "50,100,250").split(",")]
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 3
print("| tasks | scenarios | gudhi + POT operator (ms, median) |")
print("|---|---|---|")
for n in sizes:
    times = []
    for seed in range(reps):
        tl = tasks(n, seed, 150.0, 600.0)
        t0 = time.perf_counter()
        operator(tl)
        times.append((time.perf_counter() - t0) * 1e3)
    times.sort()
    print(f"| {n} | {reps} | {times[len(times) // 2]:.1f} |")
