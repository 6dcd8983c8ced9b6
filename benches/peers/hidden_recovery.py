"""How much of a hidden root a learned hidden variable recovers (#22): each case's most
probable state of the learned network's hidden variable (pyAgrum's LazyPropagation on the
case's observed values) against the root's true value, as mutual information and as the
accuracy when each learned state stands for its most common true state.

    python benches/peers/hidden_recovery.py LEARNED.bif CASES.csv TRUTH.txt

CASES.csv is what `bel learn --structure --hidden` learned from (the root's column dropped);
TRUTH.txt holds the dropped column, one value per case. The hidden variable is the learned
network's one variable that CASES.csv has no column for. Needs pyAgrum.
"""

import collections
import csv
import math
import sys

import pyagrum as gum


def main(learned, cases, truth):
    bn = gum.loadBN(learned)
    rows = list(csv.DictReader(open(cases)))
    truth = open(truth).read().split()
    hidden = [bn.variable(i).name() for i in bn.nodes() if bn.variable(i).name() not in rows[0]]
    if len(hidden) != 1:
        sys.exit(f"expected one hidden variable, found {hidden}")
    ie = gum.LazyPropagation(bn)
    pairs = []
    for r, t in zip(rows, truth):
        ie.setEvidence({k: v for k, v in r.items() if v != ""})
        ie.makeInference()
        p = ie.posterior(hidden[0]).tolist()
        pairs.append((max(range(len(p)), key=p.__getitem__), t))
    n = len(pairs)
    joint = collections.Counter(pairs)
    learned_counts = collections.Counter(x for x, _ in pairs)
    true_counts = collections.Counter(y for _, y in pairs)
    mi = sum(k / n * math.log2(k * n / (learned_counts[x] * true_counts[y])) for (x, y), k in joint.items())
    entropy = -sum(k / n * math.log2(k / n) for k in true_counts.values())
    mapped = sum(max(k for (x2, _), k in joint.items() if x2 == x) for x in learned_counts)
    print(
        f"{hidden[0]}: mutual information {mi:.3f} of the true variable's {entropy:.3f} bits; "
        f"majority-mapped accuracy {mapped / n:.3f}; commonest true value {max(true_counts.values()) / n:.3f}"
    )


if __name__ == "__main__":
    main(*sys.argv[1:4])
