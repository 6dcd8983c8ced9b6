"""bel learn --structure on a 2TBN against pgmpy's HillClimbSearch with BIC, and bel alone on
holed data: sequences sampled from a built-in DBN (water or bat) with 0%, 20% and 40% of the
cells missing, held-out sequences complete. Per row: the transition graph's structural
Hamming distance to the truth (intra- and inter-slice arcs; a reversed intra-slice arc counts
once), the prior graph's, the held-out log-likelihood per slice (bel's learned model and the
true one) and seconds (bel timed as a whole process, reading and writing included).

pgmpy has no structure search for DBNs, so it gets the same problem as a network over two
slices: the complete data's pairs of consecutive slices as cases, the previous slice's columns
roots (every arc into them forbidden), at most --max-parents parents, `bic-d`. Its transition
graph and bel's are scored by one BIC scorer, written here, on those pairs. The README's DBN
structure table comes from this script.

    pip install pgmpy pandas
    python benches/peers/pgmpy_dbn_structure.py [--bel target/release/bel] [--model water]
"""

import argparse
import json
import os
import subprocess
import tempfile
import time
import warnings

warnings.filterwarnings("ignore")

import pandas as pd
from pgmpy.estimators import ExpertKnowledge, HillClimbSearch

# The network script's structural Hamming distance and BIC, so that both tables count alike.
from pgmpy_structure import bic, shd

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
STRUCTURES = {"water": "water_2tbn_structure.json", "bat": "bat_structure.json"}


def prev(v):
    return v + "_prev"


def true_graphs(model):
    """(prior arcs, transition arcs) of the structure file, names as bel writes them."""
    s = json.load(open(os.path.join(ROOT, "data", "bayesian-networks", "dbn", STRUCTURES[model])))
    names = list(s["arity"])
    name = lambda x: x if isinstance(x, str) else names[x - 1]
    intra = [(name(p), name(c)) for p, c in s["intra_slice_edges"]]
    inter = [(prev(name(p)), name(c)) for p, c in s["inter_slice_edges_from_t_to_t_plus_1"]]
    return intra, intra + inter


def learned_graphs(path):
    """(prior arcs, transition arcs) of bel's DBN JSON."""
    m = json.load(open(path))
    prior, transition = [], []
    for v in m["variables"]:
        prior += [(p, v["name"]) for p in v["prior"]["parents"]]
        transition += [(prev(p), v["name"]) for p in v["transition"]["previous"]]
        transition += [(p, v["name"]) for p in v["transition"]["current"]]
    return prior, transition


def pairs(path):
    """A sampled CSV's pairs of consecutive slices, one row each (previous slice `_prev`)."""
    frame = pd.read_csv(path, dtype=str)
    cols = [c for c in frame.columns if c != "sequence"]
    rows = []
    for _, seq in frame.groupby("sequence", sort=False):
        v = seq[cols].values
        rows += [list(a) + list(b) for a, b in zip(v[:-1], v[1:])]
    return pd.DataFrame(rows, columns=[prev(c) for c in cols] + cols), cols


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bel", default=os.path.join(ROOT, "target", "release", "bel"))
    ap.add_argument("--model", default="water", choices=sorted(STRUCTURES))
    ap.add_argument("--sequences", type=int, default=40)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--max-parents", type=int, default=5)
    a = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="bel-dbn-structure-")

    def sample(name, seed, sequences, missing):
        out = os.path.join(tmp, name)
        subprocess.run(
            [a.bel, "sample", a.model, "--all", "--sequences", str(sequences), "--steps", str(a.steps),
             "--seed", str(seed), "--missing", str(missing), "--out", out],
            check=True, capture_output=True,
        )
        return os.path.join(out, "samples.csv")

    test = sample("test", 100_000, 20, 0.0)
    truth_prior, truth_transition = true_graphs(a.model)
    rows = []
    for missing in (0.0, 0.2, 0.4):
        data = sample(f"train{missing}", 5, a.sequences, missing)
        out = os.path.join(tmp, f"bel{missing}")
        t = time.perf_counter()
        subprocess.run(
            [a.bel, "learn", a.model, data, "--structure", "--max-parents", str(a.max_parents),
             "--test", test, "--out", out],
            check=True, capture_output=True,
        )
        seconds = time.perf_counter() - t
        m = json.load(open(os.path.join(out, "metrics.json")))
        prior, transition = learned_graphs(os.path.join(out, "learned.json"))
        row = {
            "who": "bel", "missing": missing, "transition_arcs": len(transition),
            "transition_shd": shd(transition, truth_transition), "prior_shd": shd(prior, truth_prior),
            "held_out_ll_per_slice": round(m["held_out_log_likelihood"] / m["test_slices"], 4),
            "true_held_out_ll_per_slice": round(m["true_held_out_log_likelihood"] / m["test_slices"], 4),
            "seconds": round(seconds, 3),
        }
        assert row["transition_shd"] == m["transition_structural_hamming_distance"], (row, m)
        if missing == 0.0:
            frame, cols = pairs(data)
            row["transition_bic"] = round(bic(frame, transition, cols), 2)
            truth_bic = round(bic(frame, truth_transition, cols), 2)
            forbidden = {(u, v) for v in frame.columns if v.endswith("_prev") for u in frame.columns if u != v}
            t = time.perf_counter()
            dag = HillClimbSearch(frame).estimate(
                scoring_method="bic-d", max_indegree=a.max_parents,
                expert_knowledge=ExpertKnowledge(forbidden_edges=forbidden), show_progress=False,
            )
            pg_s = time.perf_counter() - t
            pg = list(dag.edges())
            rows.append({"who": "truth", "transition_arcs": len(truth_transition), "transition_bic": truth_bic})
            rows.append(row)
            rows.append({
                "who": "pgmpy", "missing": 0.0, "transition_arcs": len(pg), "transition_shd": shd(pg, truth_transition),
                "transition_bic": round(bic(frame, pg, cols), 2), "seconds": round(pg_s, 3),
            })
        else:
            rows.append(row)
    print(json.dumps({"model": a.model, "sequences": a.sequences, "steps": a.steps,
                      "max_parents": a.max_parents, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
