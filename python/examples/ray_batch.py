"""Shard a large batch of evidence cases on one network over Ray workers and report throughput.

    python python/examples/ray_batch.py --cases 200000 --workers 1 2

On a multi-node cluster start Ray on every node (``ray start --head`` on one, ``ray start
--address HEAD:6379`` on the others), make the network readable at the same path everywhere,
and pass ``--address auto``.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import ray

import bel
import bel.ray

ROOT = Path(__file__).resolve().parents[2]


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--network", default=str(ROOT / "data/bayesian-networks/alarm.bif"))
    p.add_argument("--cases", type=int, default=200_000)
    p.add_argument("--observed", type=int, default=4, help="observed variables per case")
    p.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    p.add_argument("--address", default=None, help="a Ray cluster's address (default: a local one)")
    p.add_argument("--seed", type=int, default=1)
    a = p.parse_args()

    net = bel.Network(a.network)
    cards = np.array([len(states) for _, states in net.variables])
    rng = np.random.default_rng(a.seed)
    evidence = np.full((a.cases, len(cards)), -1, dtype=np.int64)
    rows = np.arange(a.cases)[:, None]
    cols = np.argsort(rng.random((a.cases, len(cards))), axis=1)[:, : a.observed]
    evidence[rows, cols] = (rng.random(cols.shape) * cards[cols]).astype(np.int64)

    start = time.perf_counter()
    local_m, local_lp = net.infer_batch(evidence, backend="cpu")
    local = a.cases / (time.perf_counter() - start)
    ray.init(address=a.address, num_cpus=None if a.address else max(a.workers), include_dashboard=False)
    report = {"network": a.network, "cases": a.cases, "in_process_cases_per_second": local, "ray": []}
    for w in a.workers:
        m, lp, stats = bel.ray.infer_batch(a.network, evidence, workers=w)
        assert np.array_equal(m, local_m) and np.array_equal(lp, local_lp), "sharded result differs"
        report["ray"].append(stats)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
