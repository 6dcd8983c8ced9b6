"""Shard a large batch job over Ray workers and report throughput: evidence cases on one
network, or seeded tracking runs of a hybrid DBN.

    python python/examples/ray_batch.py --cases 200000 --workers 1 2
    python python/examples/ray_batch.py --job track --runs 2000 --method hybrid:20 --workers 1 2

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
    p.add_argument("--job", choices=["infer", "track"], default="infer")
    p.add_argument("--model", default=str(ROOT / "data/bayesian-networks/dbn/two_tanks.json"))
    p.add_argument("--runs", type=int, default=2000, help="tracking runs (--job track)")
    p.add_argument("--steps", type=int, default=40, help="steps per tracking run")
    p.add_argument("--method", default="hybrid:20", help="the tracker (--job track)")
    a = p.parse_args()
    if a.job == "track":
        return track(a)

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


def track(a):
    """Seeded runs of the hybrid DBN, as the tracker sees them, filtered in process and on Ray."""
    samples = [bel.sample(a.model, a.steps, seed=a.seed + r, observed_only=True) for r in range(a.runs)]
    discrete = np.stack([s["discrete"] for s in samples])
    continuous = np.stack([s["continuous"] for s in samples])
    start = time.perf_counter()
    local = bel.track_runs(a.model, discrete, continuous, method=a.method, backend="cpu", seed=a.seed)
    local_rate = a.runs * a.steps / (time.perf_counter() - start)
    ray.init(address=a.address, num_cpus=None if a.address else max(a.workers), include_dashboard=False)
    report = {"model": a.model, "method": a.method, "runs": a.runs, "steps": a.steps}
    report["in_process_sequence_steps_per_second"] = local_rate
    report["ray"] = []
    for w in a.workers:
        out = bel.ray.track_runs(a.model, discrete, continuous, method=a.method, seed=a.seed, workers=w)
        for key in ("marginals", "means", "variances", "log_likelihood"):
            assert np.array_equal(out[key], local[key]), f"sharded {key} differs"
        report["ray"].append(out["stats"])
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
