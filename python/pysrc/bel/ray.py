"""Batch jobs across machines on Ray: one bel engine per worker, shards in, results back in order.

    >>> import numpy as np, ray, bel, bel.ray
    >>> ray.init()                       # or ray.init(address="auto") on a cluster
    >>> evidence = np.full((1_000_000, 37), -1, dtype=np.int64)
    >>> marginals, log_p, stats = bel.ray.infer_batch("alarm.bif", evidence, workers=8)

Hybrid DBN tracking shards the same way: ``bel.ray.track_runs(model, discrete, continuous,
workers=8)`` splits a batch of runs (arrays ``[runs, steps, variables]``) over the workers,
each filtering its runs with ``bel.track_runs`` and the particle filter's seed of its first
run, so the gathered answer equals the single-process one exactly.

Each worker is a Ray actor that reads the network once and answers its shards with
``bel.Network.infer_batch`` (the GIL released, the CPU twins on the worker's cores, or its GPU
with ``backend="gpu"`` and ``gpus_per_worker=1``). The path must be readable on every node (a
shared file system, or the same checkout everywhere). Results are gathered in shard order, so
the answer equals the single-process one exactly on the CPU engine.
"""

import time
from typing import Optional

import numpy as np

import ray

from . import Network, track_runs as _track_runs


@ray.remote
class Worker:
    """One bel engine: the network read once, shards answered on request."""

    def __init__(self, path: str, backend: Optional[str]):
        self.net = Network(path)
        self.backend = backend

    def infer_batch(self, evidence: np.ndarray):
        return self.net.infer_batch(evidence, backend=self.backend)


@ray.remote
class Tracker:
    """One bel engine filtering shards of hybrid DBN runs."""

    def __init__(self, model: str, method: str, backend: Optional[str]):
        self.model, self.method, self.backend = model, method, backend

    def track(self, discrete: np.ndarray, continuous: np.ndarray, seed: int):
        return _track_runs(self.model, discrete, continuous, method=self.method, backend=self.backend, seed=seed)


def infer_batch(
    path: str,
    evidence: np.ndarray,
    *,
    workers: int = 2,
    shards: Optional[int] = None,
    backend: Optional[str] = "cpu",
    cpus_per_worker: float = 1,
    gpus_per_worker: float = 0,
):
    """Exact marginals of a discrete network for ``evidence`` (``[cases, variables]`` state
    indices, -1 unobserved), sharded over ``workers`` Ray actors in ``shards`` pieces (default:
    4 per worker, so a slow worker does not hold the others up). Returns ``(marginals [cases,
    variables, states], log_prob_evidence [cases], stats)``; ``stats`` gives the workers, the
    shards, the seconds and the cases per second. Ray must be initialised."""
    if workers < 1:
        raise ValueError("bel.ray.infer_batch needs at least one worker")
    evidence = np.ascontiguousarray(evidence, dtype=np.int64)
    shards = max(1, min(shards or 4 * workers, len(evidence)))
    start = time.perf_counter()
    pool = [
        Worker.options(num_cpus=cpus_per_worker, num_gpus=gpus_per_worker).remote(path, backend)
        for _ in range(workers)
    ]
    pieces = np.array_split(evidence, shards)
    refs = [pool[i % workers].infer_batch.remote(piece) for i, piece in enumerate(pieces)]
    results = ray.get(refs)
    marginals = np.concatenate([m for m, _ in results])
    log_p = np.concatenate([lp for _, lp in results])
    seconds = time.perf_counter() - start
    for w in pool:
        ray.kill(w)
    stats = {"workers": workers, "shards": shards, "seconds": seconds, "cases_per_second": len(evidence) / seconds}
    return marginals, log_p, stats


def track_runs(
    model: str,
    discrete: np.ndarray,
    continuous: np.ndarray,
    *,
    method: str = "exact",
    seed: int = 1,
    workers: int = 2,
    shards: Optional[int] = None,
    backend: Optional[str] = "cpu",
    cpus_per_worker: float = 1,
    gpus_per_worker: float = 0,
):
    """``bel.track_runs`` over ``workers`` Ray actors in ``shards`` pieces of runs (default: 4
    per worker). Run ``i`` keeps the particle filter's seed ``seed + i`` whatever shard it
    lands in. Returns ``bel.track_runs``'s dict, the pieces gathered in order, with ``stats``
    (workers, shards, seconds, runs and sequence-steps per second). Ray must be initialised."""
    if workers < 1:
        raise ValueError("bel.ray.track_runs needs at least one worker")
    discrete = np.ascontiguousarray(discrete, dtype=np.int64)
    continuous = np.ascontiguousarray(continuous, dtype=np.float64)
    if len(discrete) != len(continuous):
        raise ValueError(f"{len(discrete)} discrete runs and {len(continuous)} continuous runs")
    shards = max(1, min(shards or 4 * workers, len(discrete)))
    start = time.perf_counter()
    pool = [
        Tracker.options(num_cpus=cpus_per_worker, num_gpus=gpus_per_worker).remote(model, method, backend)
        for _ in range(workers)
    ]
    bounds = np.array_split(np.arange(len(discrete)), shards)
    refs = [
        pool[i % workers].track.remote(discrete[b[0] : b[-1] + 1], continuous[b[0] : b[-1] + 1], seed + int(b[0]))
        for i, b in enumerate(bounds)
        if len(b)
    ]
    results = ray.get(refs)
    seconds = time.perf_counter() - start
    for w in pool:
        ray.kill(w)
    out = {key: np.concatenate([r[key] for r in results]) for key in ("marginals", "means", "variances", "log_likelihood")}
    runs, steps = discrete.shape[:2]
    out["seconds"] = seconds
    out["stats"] = {
        "workers": workers,
        "shards": shards,
        "seconds": seconds,
        "runs_per_second": runs / seconds,
        "sequence_steps_per_second": runs * steps / seconds,
    }
    return out
