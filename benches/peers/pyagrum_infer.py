#!/usr/bin/env python3
"""pyAgrum (C++ LazyPropagation) timing for `bel bench infer --peer`: for each BIF file given
(gzip allowed), the median over REPS runs, after one untimed run (as bel times its own), of
building the inference engine, makeInference() and reading every posterior with no evidence.
Prints one JSON object {path: milliseconds}.
pyAgrum is a peer to compare with, never a dependency of bel: `pip install pyagrum`."""
import gzip, json, os, statistics, sys, tempfile, time

import pyagrum as gum

REPS = int(os.environ.get("REPS", "5"))
out = {}
for path in sys.argv[1:]:
    src = path
    if path.endswith(".gz"):
        tmp = tempfile.NamedTemporaryFile(suffix=".bif", delete=False)
        tmp.write(gzip.open(path).read())
        tmp.close()
        src = tmp.name
    bn = gum.loadBN(src)
    times = []
    for rep in range(REPS + 1):
        t = time.perf_counter()
        ie = gum.LazyPropagation(bn)
        ie.makeInference()
        for n in bn.nodes():
            ie.posterior(n)
        if rep > 0:
            times.append(time.perf_counter() - t)
    out[path] = 1e3 * statistics.median(times)
    if src != path:
        os.unlink(src)
print(json.dumps(out))
