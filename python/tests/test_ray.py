"""bel.ray on a local Ray cluster of 2 workers: the sharded answer equals the single-process one."""

from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray")

import bel  # noqa: E402
import bel.ray  # noqa: E402

ALARM = str(Path(__file__).resolve().parents[2] / "data/bayesian-networks/alarm.bif")


@pytest.fixture(scope="module")
def cluster():
    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True)
    yield
    ray.shutdown()


def test_sharded_marginals_equal_the_single_process_ones(cluster):
    net = bel.Network(ALARM)
    cards = [len(s) for _, s in net.variables]
    rng = np.random.default_rng(3)
    evidence = np.full((2_000, len(cards)), -1, dtype=np.int64)
    for i in range(len(evidence)):
        for v in rng.choice(len(cards), size=3, replace=False):
            evidence[i, v] = rng.integers(cards[v])
    # One impossible-free batch, answered in one process and over 2 workers in 7 shards.
    single_m, single_lp = net.infer_batch(evidence, backend="cpu")
    m, lp, stats = bel.ray.infer_batch(ALARM, evidence, workers=2, shards=7)
    assert stats["workers"] == 2 and stats["shards"] == 7 and stats["cases_per_second"] > 0
    assert np.array_equal(m, single_m) and np.array_equal(lp, single_lp)


def test_a_worker_error_reaches_the_caller_as_bels(cluster):
    with pytest.raises(Exception, match="columns"):
        bel.ray.infer_batch(ALARM, np.zeros((4, 3), dtype=np.int64), workers=1)


def test_sharded_tracking_equals_the_single_process_one(cluster):
    model = str(Path(__file__).resolve().parents[2] / "data/bayesian-networks/dbn/two_tanks.json")
    samples = [bel.sample(model, 15, seed=200 + r, observed_only=True) for r in range(11)]
    discrete = np.stack([s["discrete"] for s in samples])
    continuous = np.stack([s["continuous"] for s in samples])
    # The particle filter's seeds follow the run, not the shard it lands in.
    single = bel.track_runs(model, discrete, continuous, method="rbpf:30", backend="cpu", seed=9)
    sharded = bel.ray.track_runs(model, discrete, continuous, method="rbpf:30", seed=9, workers=2, shards=4)
    assert sharded["stats"]["workers"] == 2 and sharded["stats"]["sequence_steps_per_second"] > 0
    for key in ("marginals", "means", "variances", "log_likelihood"):
        assert np.array_equal(sharded[key], single[key]), key
