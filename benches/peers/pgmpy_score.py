"""pgmpy's BDeu and BIC of a network's own graph on a cases CSV, to set beside the
`true_score_value` that `bel learn NETWORK DATA --structure --score S --out DIR` writes to
metrics.json (complete data only).

    python benches/peers/pgmpy_score.py data/bayesian-networks/cancer.bif cases.csv
"""

import json
import sys

import pandas as pd
from pgmpy.estimators import BDeu, BIC
from pgmpy.readwrite import BIFReader

net = BIFReader(sys.argv[1]).get_model()
data = pd.read_csv(sys.argv[2], dtype=str)
print(json.dumps({
    "peer": "pgmpy",
    "bdeu_ess_1": BDeu(data, equivalent_sample_size=1.0).score(net),
    "bdeu_ess_10": BDeu(data, equivalent_sample_size=10.0).score(net),
    "bic": BIC(data).score(net),
}))
