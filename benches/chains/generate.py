#!/usr/bin/env python3
"""Chain networks for timing `bel infer` on trivial structures (issue: super-linear cost).

    python3 benches/chains/generate.py DIR        # writes the files below into DIR
    benches/chains/time.sh DIR                    # times `bel infer` on each (see there)

Files: chain_{5k,20k,200k}.bif and .uai, binary chains X0 -> X1 -> ... with
P(X0 = 0) = 0.6 and P(Xi = Xi-1) = 0.9; clg_chain_{1k,2k,100k}.json, linear-Gaussian chains
X0 ~ N(0, 1), Xi = 0.9 Xi-1 + 0.5 + N(0, 0.19).
"""
import os
import sys


def bif(n, path):
    with open(path, "w") as f:
        f.write(f"network chain{n} {{\n}}\n")
        for i in range(n):
            f.write(f"variable X{i} {{\n  type discrete [ 2 ] {{ a, b }};\n}}\n")
        f.write("probability ( X0 ) {\n  table 0.6, 0.4;\n}\n")
        for i in range(1, n):
            f.write(f"probability ( X{i} | X{i - 1} ) {{\n  (a) 0.9, 0.1;\n  (b) 0.1, 0.9;\n}}\n")


def uai(n, path):
    with open(path, "w") as f:
        f.write(f"BAYES\n{n}\n{' '.join(['2'] * n)}\n{n}\n1 0\n")
        for i in range(1, n):
            f.write(f"2 {i - 1} {i}\n")
        f.write("\n2\n 0.6 0.4\n")
        for i in range(1, n):
            f.write("\n4\n 0.9 0.1\n 0.1 0.9\n")


def clg(n, path):
    with open(path, "w") as f:
        f.write(f'{{\n "name": "clg_chain{n}",\n "discrete": {{}},\n "continuous": {{\n')
        rows = ['  "X0": { "discrete_parents": [], "continuous_parents": [], "table": '
                '[ { "given": {}, "intercept": 0.0, "coefficients": {}, "variance": 1.0 } ] }']
        for i in range(1, n):
            rows.append(f'  "X{i}": {{ "discrete_parents": [], "continuous_parents": ["X{i - 1}"], "table": '
                        f'[ {{ "given": {{}}, "intercept": 0.5, "coefficients": {{ "X{i - 1}": 0.9 }}, '
                        f'"variance": 0.19 }} ] }}')
        f.write(",\n".join(rows))
        f.write("\n }\n}\n")


def main():
    out = sys.argv[1] if len(sys.argv) > 1 else "chains"
    os.makedirs(out, exist_ok=True)
    for n, tag in [(5000, "5k"), (20000, "20k"), (200000, "200k")]:
        bif(n, os.path.join(out, f"chain_{tag}.bif"))
        uai(n, os.path.join(out, f"chain_{tag}.uai"))
    for n, tag in [(1000, "1k"), (2000, "2k"), (100000, "100k")]:
        clg(n, os.path.join(out, f"clg_chain_{tag}.json"))


if __name__ == "__main__":
    main()
