"""bel learn --structure against pgmpy's HillClimbSearch with BIC on complete data sampled
from a bundled network: structural Hamming distance to the true graph, BIC of the learned
graph (one scorer, written here, for both), seconds. The README's structure table comes from
this script.

    pip install pgmpy pandas
    python benches/peers/pgmpy_structure.py [--bel target/release/bel] [--net alarm] [--cases 5000]
"""

import argparse
import json
import math
import os
import subprocess
import tempfile
import time
import warnings
from collections import Counter

warnings.filterwarnings("ignore")

import pandas as pd
from pgmpy.estimators import HillClimbSearch
from pgmpy.readwrite import BIFReader

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def shd(a, b):
    """Arcs in one graph and not the other, a reversed arc counting once."""
    a, b = set(a), set(b)
    linked = lambda e, g: e in g or (e[1], e[0]) in g
    return sum(1 for e in a if e not in b) + sum(1 for e in b if not linked(e, a))


def bic(frame, edges, children=None):
    """BIC of the families of `children` (every column by default) with the parents `edges`
    give them."""
    parents = {v: [] for v in (frame.columns if children is None else children)}
    for u, v in edges:
        parents[v].append(u)
    n = len(frame)
    total = 0.0
    for v, ps in parents.items():
        r = frame[v].nunique()
        q = math.prod(frame[p].nunique() for p in ps) if ps else 1
        joint = Counter(map(tuple, frame[ps + [v]].values.tolist()))
        marg = Counter(map(tuple, frame[ps].values.tolist())) if ps else {(): n}
        total += sum(c * math.log(c / marg[k[:-1]]) for k, c in joint.items())
        total -= 0.5 * math.log(n) * (r - 1) * q
    return total


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bel", default=os.path.join(ROOT, "target", "release", "bel"))
    ap.add_argument("--net", default="alarm")
    ap.add_argument("--cases", type=int, default=5000)
    ap.add_argument("--max-parents", type=int, default=3)
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bel-structure-")
    path = os.path.join(ROOT, "data", "bayesian-networks", f"{a.net}.bif")
    subprocess.run([a.bel, "sample", path, "--cases", str(a.cases), "--seed", "7", "--out", os.path.join(tmp, "cases")], check=True)
    data = os.path.join(tmp, "cases", "samples.csv")
    truth = list(BIFReader(path).get_model().edges())
    frame = pd.read_csv(data, dtype=str)

    out = os.path.join(tmp, "bel")
    t = time.perf_counter()
    subprocess.run(
        [a.bel, "learn", path, data, "--structure", "--max-parents", str(a.max_parents), "--out", out],
        check=True, capture_output=True,
    )
    bel_s = time.perf_counter() - t
    bel_edges = list(BIFReader(os.path.join(out, "learned.bif")).get_model().edges())

    t = time.perf_counter()
    dag = HillClimbSearch(frame).estimate(scoring_method="bic-d", max_indegree=a.max_parents, show_progress=False)
    pg_s = time.perf_counter() - t
    pg_edges = list(dag.edges())

    rows = [
        ("truth", truth, 0.0),
        ("bel", bel_edges, bel_s),
        ("pgmpy", pg_edges, pg_s),
    ]
    result = [
        {"who": w, "arcs": len(e), "shd": shd(e, truth), "bic": round(bic(frame, e), 2), "seconds": round(s, 3)}
        for w, e, s in rows
    ]
    print(json.dumps({"net": a.net, "cases": a.cases, "max_parents": a.max_parents, "rows": result}, indent=1))


if __name__ == "__main__":
    main()
