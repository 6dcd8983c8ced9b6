"""EM on a network of known structure from cases with missing cells: `bel learn NET DATA
--pseudo-count 1 --iterations K` against pyAgrum's BNLearner with EM and a smoothing prior of
1 (pyAgrum refuses a parent state no case shows without one) run for K iterations, both from
NET's own tables (pyAgrum's noise 0). The two are the same algorithm, MAP-EM under Laplace
smoothing. pyAgrum ends EM early when the log-likelihood falls ("likelihood divergence"),
which a pseudo-count can make happen while the posterior still climbs, so the iterations each
ran are printed. Prints each one's seconds (bel timed as a whole process, reading and writing
included; pyAgrum its learnParameters call alone), iterations, the log-likelihood of DATA
under each learned network (both scored by bel on the same data) and the largest difference
between their CPT entries.

    pip install pyagrum
    bel sample data/bayesian-networks/water.bif --cases 5000 --seed 7 --missing 0.2 --out w
    python benches/peers/pyagrum_em.py data/bayesian-networks/water.bif w/samples.csv [--iterations 8] [--bel target/release/bel]
"""

import argparse
import json
import os
import subprocess
import tempfile
import time

import pyagrum as gum

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def bel_log_likelihood(bel, net, data, out):
    """ln P(data) under `net`'s tables: `bel learn --iterations 0` scores them."""
    subprocess.run([bel, "learn", net, data, "--iterations", "0", "--out", out, "-q"], check=True)
    with open(os.path.join(out, "metrics.json")) as f:
        return float(json.load(f)["log_likelihood"][-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("net")
    ap.add_argument("data")
    ap.add_argument("--bel", default=os.path.join(ROOT, "target", "release", "bel"))
    ap.add_argument("--iterations", type=int, default=8)
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bel-pyagrum-em-")
    with open(a.data) as f:
        cases = sum(1 for _ in f) - 1

    t = time.perf_counter()
    subprocess.run(
        [a.bel, "learn", a.net, a.data, "--pseudo-count", "1", "--iterations", str(a.iterations), "--out",
         os.path.join(tmp, "bel"), "-q"],
        check=True,
    )
    bel_s = time.perf_counter() - t
    with open(os.path.join(tmp, "bel", "metrics.json")) as f:
        bel_iterations = json.load(f)["iterations"]
    bel_net = os.path.join(tmp, "bel", "learned.bif")

    bn = gum.loadBN(a.net)
    learner = gum.BNLearner(a.data, bn, [""])
    learner.useSmoothingPrior(1.0)
    learner.useEM(1e-4, noise=0.0)
    learner.EMdisableEpsilon()
    learner.EMdisableMinEpsilonRate()
    learner.EMenableMaxIter()
    learner.EMsetMaxIter(a.iterations)
    t = time.perf_counter()
    learned = learner.learnParameters(bn)
    agrum_s = time.perf_counter() - t
    # Written as bel's JSON at full precision: pyAgrum's own writers round entries to 6
    # digits, and bel refuses rows that then sum 1e-6 from 1.
    agrum_net = os.path.join(tmp, "pyagrum.json")
    discrete = {}
    for node in learned.nodes():
        var = learned.variable(node)
        parents = [learned.variable(p).name() for p in bn.parents(node)]
        # toarray's axes run in the reverse of the tensor's names: this puts the parents first
        # (the first slowest) and the child last, as bel's tables are laid out.
        table = learned.cpt(node).reorganize([var.name()] + parents[::-1]).toarray()
        sums = table.sum(axis=-1, keepdims=True)
        assert abs(sums - 1).max() < 1e-6, f"{var.name()}: the child is not the last axis"
        discrete[var.name()] = {"states": list(var.labels()), "parents": parents, "cpt": (table / sums).ravel().tolist()}
    with open(agrum_net, "w") as f:
        json.dump({"name": "pyagrum_em", "discrete": discrete}, f)

    # Both files keep NET's state order; only the tables' variable order may differ.
    mine = gum.loadBN(bel_net)
    diff = 0.0
    for node in learned.nodes():
        theirs = learned.cpt(node)
        ours = mine.cpt(mine.idFromName(learned.variable(node).name())).reorganize(list(theirs.names))
        diff = max(diff, float(abs(theirs.toarray() - ours.toarray()).max()))
    # pyAgrum holds tables at about float32 precision (its reader rounds by up to 3e-8), so
    # differences below 1e-7 are its rounding.

    rows = [
        {"who": "bel", "seconds": round(bel_s, 2), "iterations": bel_iterations,
         "log_likelihood": bel_log_likelihood(a.bel, bel_net, a.data, os.path.join(tmp, "score_bel"))},
        {"who": "pyagrum", "seconds": round(agrum_s, 2), "iterations": learner.EMnbrIterations(),
         "log_likelihood": bel_log_likelihood(a.bel, agrum_net, a.data, os.path.join(tmp, "score_agrum"))},
    ]
    print(json.dumps({"net": a.net, "cases": cases, "rows": rows, "max_cpt_difference": diff}, indent=1))


if __name__ == "__main__":
    main()
