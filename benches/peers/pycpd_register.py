#!/usr/bin/env python3
"""pycpd's side of `bel figure registration --peer`: the same task bel's CPD solves, on the same
inputs. Reads one JSON file (argument) with `moving` (the model's farthest-point samples),
`model` (every model vertex), `target` (every scan vertex), `beta`, `lambda`, `tolerance` and
`max_iterations`; runs pycpd's RigidRegistration (its defaults), then DeformableRegistration
of the rigidly moved samples (alpha = lambda, beta, tolerance, max_iterations), and prints one
JSON object: `seconds` (both stages), `rigid_moving` and `rigid_model` (the samples and every
model vertex under the rigid transform) and `warped` (the samples after the warp). bel turns
them into correspondences exactly as it does its own CPD's. pycpd is a peer to compare with,
never a dependency of bel: `pip install pycpd`."""
import json, sys, time

import numpy as np
from pycpd import DeformableRegistration, RigidRegistration

task = json.load(open(sys.argv[1]))
Y = np.asarray(task["moving"], dtype=float)
M = np.asarray(task["model"], dtype=float)
X = np.asarray(task["target"], dtype=float)
t = time.perf_counter()
rigid = RigidRegistration(X=X, Y=Y)
TY, (s, R, tr) = rigid.register()
warp = DeformableRegistration(
    X=X, Y=TY, alpha=task["lambda"], beta=task["beta"], tolerance=task["tolerance"],
    max_iterations=task["max_iterations"],
)
W, _ = warp.register()
seconds = time.perf_counter() - t
print(json.dumps({
    "seconds": seconds,
    "rigid_moving": TY.tolist(),
    "rigid_model": rigid.transform_point_cloud(Y=M).tolist(),
    "warped": W.tolist(),
}))
