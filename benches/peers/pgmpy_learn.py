"""bel learn against pgmpy's estimators on ALARM: ML from complete cases, EM with one hidden
(latent) column. The README's learning table comes from this script.

    pip install pgmpy pandas
    python benches/peers/pgmpy_learn.py [--bel target/release/bel] [--cases 20000] [--em-cases 2000]

Data are drawn by `bel sample`; both tools learn from the same CSV. For EM the learned
networks are scored on the same data by `bel learn ... --iterations 0` (which prints the
log-likelihood of the given tables).
"""

import argparse
import itertools
import os
import json
import subprocess
import tempfile
import time
import warnings

warnings.filterwarnings("ignore")

import numpy as np
import pandas as pd
from pgmpy.estimators import ExpectationMaximization
from pgmpy.parameter_estimator import DiscreteMLE
from pgmpy.readwrite import BIFReader, BIFWriter

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ALARM = os.path.join(ROOT, "data", "bayesian-networks", "alarm.bif")


def run(cmd):
    t = time.perf_counter()
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return out, time.perf_counter() - t


def aligned_max_difference(a, b):
    """Largest |a - b| over two pgmpy models' CPT entries, matched by state and parent names."""
    worst = 0.0
    for cpd in a.get_cpds():
        other = b.get_cpds(cpd.variable)
        sa, sb = cpd.state_names, other.state_names
        rows = [sb[cpd.variable].index(s) for s in sa[cpd.variable]]
        vb = other.get_values()[rows]
        ev_a, ev_b = cpd.get_evidence()[::-1], other.get_evidence()[::-1]
        if ev_a:
            cols_b = {c: i for i, c in enumerate(itertools.product(*[sb[e] for e in ev_b]))}
            perm = [
                cols_b[tuple(dict(zip(ev_a, c))[e] for e in ev_b)]
                for c in itertools.product(*[sa[e] for e in ev_a])
            ]
            vb = vb[:, perm]
        worst = max(worst, float(np.abs(cpd.get_values() - vb).max()))
    return worst


def log_likelihood(bel, net, data):
    """ln P(data) under `net`'s own tables: `bel learn --iterations 0` scores them."""
    scored = os.path.join(os.path.dirname(data), "scored")
    run([bel, "learn", net, data, "--out", scored, "--iterations", "0"])
    with open(os.path.join(scored, "metrics.json")) as f:
        return float(json.load(f)["log_likelihood"][-1])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bel", default=os.path.join(ROOT, "target", "release", "bel"))
    ap.add_argument("--cases", type=int, default=20000)
    ap.add_argument("--em-cases", type=int, default=2000)
    ap.add_argument("--hidden", default="LVFAILURE")
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bel-pgmpy-")
    run([a.bel, "sample", ALARM, "--cases", str(a.cases), "--seed", "1", "--out", os.path.join(tmp, "full")])
    full = os.path.join(tmp, "full", "samples.csv")

    _, bel_ml = run([a.bel, "learn", ALARM, full, "--out", os.path.join(tmp, "ml")])
    ml = os.path.join(tmp, "ml", "learned.bif")
    model = BIFReader(ALARM).get_model()
    model.remove_cpds(*model.get_cpds())
    frame = pd.read_csv(full, dtype=str)
    t = time.perf_counter()
    model.fit(frame, estimator=DiscreteMLE())
    pg_ml = time.perf_counter() - t
    diff = aligned_max_difference(model, BIFReader(ml).get_model())
    print(f"ML, {a.cases} complete cases: bel {bel_ml:.2f} s (process), pgmpy {pg_ml:.2f} s (fit); max |difference| {diff:.3g}")

    hidden = os.path.join(tmp, "hidden.csv")
    frame.drop(columns=[a.hidden]).iloc[: a.em_cases].to_csv(hidden, index=False)
    out, bel_t = run([a.bel, "learn", ALARM, hidden, "--out", os.path.join(tmp, "bel_em"), "--start", "random"])
    bel_em = os.path.join(tmp, "bel_em", "learned.bif")
    latent = BIFReader(ALARM).get_model()
    latent.remove_cpds(*latent.get_cpds())
    latent.latents = {a.hidden}
    t = time.perf_counter()
    cpds = ExpectationMaximization(latent, pd.read_csv(hidden, dtype=str)).get_parameters(
        latent_card={a.hidden: 2}, max_iter=100, n_jobs=1, seed=1, show_progress=False
    )
    pg_t = time.perf_counter() - t
    latent.add_cpds(*cpds)
    pg_em = os.path.join(tmp, "pgmpy_em.bif")
    BIFWriter(latent).write_bif(pg_em)
    print(
        f"EM, {a.em_cases} cases, {a.hidden} hidden: bel {bel_t:.2f} s, log-likelihood {log_likelihood(a.bel, bel_em, hidden):.4f}; "
        f"pgmpy {pg_t:.1f} s, log-likelihood {log_likelihood(a.bel, pg_em, hidden):.4f}"
    )


if __name__ == "__main__":
    main()
