#!/usr/bin/env python3
"""Dem Bones (Le & Deng's smooth skinning decomposition with rigid bones, SIGGRAPH 2012, via
`pip install py-dem-bones`) on the same meshes and part counts as `bel bench articulate`: the
reconstruction RMS of every posed mesh from the rest pose, the bones' transforms and the
skinning weights (linear blend skinning), and the seconds of the solve.

Usage: dem_bones.py CASES.json
CASES.json: {"parts": [2, 3, ...], "influences": [1, 4], "iterations": 30,
             "datasets": [{"name": ..., "meshes": [rest.ply, pose1.ply, ...]}, ...]}
Prints one JSON document: {"peer": ..., "version": ..., "rows": [{dataset, parts, bones,
influences, rms, seconds}, ...]}. Meshes are ASCII PLY (x y z first, triangles).
"""
import json
import sys
import time

import numpy as np
import py_dem_bones as pdb


def read_ascii_ply(path):
    with open(path) as f:
        text = f.read().split("\n")
    end = text.index("end_header")
    header = text[:end]
    if not any(l.strip() == "format ascii 1.0" for l in header):
        raise SystemExit(f"{path}: only ASCII PLY is read here")
    nv = int(next(l for l in header if l.startswith("element vertex")).split()[2])
    nf = int(next(l for l in header if l.startswith("element face")).split()[2])
    body = text[end + 1:]
    v = np.array([[float(x) for x in l.split()[:3]] for l in body[:nv]])
    f = np.array([[int(x) for x in l.split()[1:4]] for l in body[nv:nv + nf]], dtype=np.int64)
    return v, f


def reconstruct(rest, weights, transforms):
    """Linear blend skinning: (F, V, 3) from (V, 3), (B, V) and (F, B, 4, 4)."""
    homo = np.hstack([rest, np.ones((rest.shape[0], 1))])  # (V, 4)
    moved = np.einsum("fbij,vj->fbvi", transforms, homo)[..., :3]  # (F, B, V, 3)
    return np.einsum("bv,fbvi->fvi", weights, moved)


def main():
    cases = json.load(open(sys.argv[1]))
    rows = []
    for d in cases["datasets"]:
        meshes = [read_ascii_ply(p) for p in d["meshes"]]
        rest, faces = meshes[0]
        poses = np.stack([m[0] for m in meshes[1:]])
        for parts in cases["parts"]:
            for infl in cases["influences"]:
                t = time.perf_counter()
                r = pdb.solve_skinning(rest, poses, parts, faces=faces, max_influences=infl,
                                       iterations=cases.get("iterations", 30))
                seconds = time.perf_counter() - t
                rec = reconstruct(rest, r.weights, r.transforms)
                rms = float(np.sqrt(np.mean(np.sum((rec - poses) ** 2, axis=2))))
                rows.append({"dataset": d["name"], "parts": parts, "bones": int(r.weights.shape[0]),
                             "influences": infl, "rms": rms, "seconds": seconds})
                print(f"{d['name']} parts {parts} infl {infl}: rms {rms:.5f} {seconds:.2f}s", file=sys.stderr)
    print(json.dumps({"peer": "py-dem-bones", "version": pdb.__version__, "rows": rows}))


if __name__ == "__main__":
    main()
