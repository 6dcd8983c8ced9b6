"""GTSAM on the measurements bel's SLAM filters see: the offline smoothing reference of #19.

Reads the files `bel slam --dataset sim:<seed> --measurements --out DIR` writes (setup.json,
odometry.csv, detections.csv, truth.csv; `robots:R:SEED` for several robots, each row naming
its robot) and solves the whole trajectory and map as a factor graph: a prior on each robot's
first pose (its known start moved by the odometry before its first scan), one BetweenFactorPose2
per pair of one robot's consecutive scans (the odometry between them composed through the same
velocity model, with its covariance propagated from the per-step control noise), and one
BearingRangeFactor2D per detection; the robots share the landmarks. GTSAM is given the
simulator's true data association (clutter left out), which the filters must find themselves,
so it is a reference, not a like-for-like competitor.

Two solutions: batch Levenberg-Marquardt over everything (the smoothed trajectory, using future
measurements), and iSAM2 updated scan by scan, scoring each scan's newest pose (what a filter
reports at that scan). Prints one JSON object: RMS against the true poses and seconds of each.

    python benches/peers/gtsam_slam.py DIR
"""

import csv
import importlib.metadata
import json
import math
import sys
import time

import gtsam
import numpy as np


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def robot(row):
    """The row's robot: 0 where the files have no robot column (one robot)."""
    return int(row.get("robot") or 0)


def velocity_step(pose, u, dt):
    x, y, th = pose
    v, w = u
    s, c = math.sin(th), math.cos(th)
    new = (x + dt * v * c, y + dt * v * s, th + dt * w)
    f = np.array([[1.0, 0.0, -dt * v * s], [0.0, 1.0, dt * v * c], [0.0, 0.0, 1.0]])
    g = np.array([[dt * c, 0.0], [dt * s, 0.0], [0.0, dt]])
    return new, f, g


def relative(controls, q):
    """The motion between two scans in the first scan's frame, and its covariance."""
    pose, cov = (0.0, 0.0, 0.0), np.zeros((3, 3))
    for u, dt in controls:
        pose, f, g = velocity_step(pose, u, dt)
        cov = f @ cov @ f.T + g @ q @ g.T
    # The velocity model's noise has rank 2 per step; a tiny floor keeps the information finite.
    return gtsam.Pose2(*pose), cov + 1e-10 * np.eye(3)


def main(folder):
    setup = json.load(open(f"{folder}/setup.json"))
    if setup["motion"] != "velocity":
        sys.exit("the GTSAM reference is written for the simulator's velocity model")
    q = np.diag(np.square(setup["control_noise"]))
    sr, sb = setup["measurement_noise"]
    odometry = [(float(r["t"]), (float(r["u1"]), float(r["u2"])), float(r["dt"]), robot(r))
                for r in read(f"{folder}/odometry.csv")]
    truth = read(f"{folder}/truth.csv")
    scans = [(int(r["scan"]), float(r["t"]), robot(r)) for r in truth]
    starts = setup.get("robot_starts", [setup["start_pose"]])
    detections = {}
    for r in read(f"{folder}/detections.csv"):
        if r["source"] != "":
            detections.setdefault(int(r["scan"]), []).append((float(r["range"]), float(r["bearing"]), int(r["source"])))

    X = gtsam.symbol_shorthand.X
    L = gtsam.symbol_shorthand.L
    bearing_range = gtsam.noiseModel.Diagonal.Sigmas(np.array([sb, sr]))

    # The odometry of each scan: its robot's steps stamped after that robot's previous scan,
    # up to the scan's own time (a scan stamped t sees the pose after the step stamped t).
    by_robot = {}
    for t, u, dt, r in odometry:
        by_robot.setdefault(r, []).append((t, u, dt))
    next_step = {r: 0 for r in by_robot}
    last_t = {}
    graph_steps = []
    for _, t, r in scans:
        steps, k, own = [], next_step.get(r, 0), by_robot.get(r, [])
        while k < len(own) and own[k][0] <= t + 1e-9:
            if own[k][0] > last_t.get(r, -math.inf) + 1e-9:
                steps.append((own[k][1], own[k][2]))
            k += 1
        next_step[r] = k
        graph_steps.append(steps)
        last_t[r] = t

    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    isam = gtsam.ISAM2(gtsam.ISAM2Params())
    online = []
    seen = set()
    # Per robot: the index of its last scan and its pose there.
    last, poses = {}, {}
    isam_seconds = 0.0
    for i, (scan, _, r) in enumerate(scans):
        new_graph = gtsam.NonlinearFactorGraph()
        new_values = gtsam.Values()
        rel, cov = relative(graph_steps[i], q)
        if r not in last:
            # The start pose is known; the steps before the first scan move it.
            poses[r] = gtsam.Pose2(*starts[r]).compose(rel)
            new_graph.add(gtsam.PriorFactorPose2(X(i), poses[r], gtsam.noiseModel.Gaussian.Covariance(cov)))
        else:
            new_graph.add(gtsam.BetweenFactorPose2(X(last[r]), X(i), rel, gtsam.noiseModel.Gaussian.Covariance(cov)))
            poses[r] = poses[r].compose(rel)
        pose = poses[r]
        new_values.insert(X(i), pose)
        for rng, brg, j in detections.get(scan, []):
            new_graph.add(gtsam.BearingRangeFactor2D(X(i), L(j), gtsam.Rot2(brg), rng, bearing_range))
            if j not in seen:
                seen.add(j)
                a = pose.theta() + brg
                new_values.insert(L(j), gtsam.Point2(pose.x() + rng * math.cos(a), pose.y() + rng * math.sin(a)))
        graph.push_back(new_graph)
        initial.insert(new_values)
        t0 = time.perf_counter()
        isam.update(new_graph, new_values)
        estimate = isam.calculateEstimatePose2(X(i))
        isam_seconds += time.perf_counter() - t0
        online.append((estimate.x(), estimate.y()))
        poses[r], last[r] = estimate, i

    t0 = time.perf_counter()
    batch = gtsam.LevenbergMarquardtOptimizer(graph, initial).optimize()
    batch_seconds = time.perf_counter() - t0

    true_xy = [(float(r["x"]), float(r["y"])) for r in truth]

    def rms(xy):
        return math.sqrt(sum((a - c) ** 2 + (b - d) ** 2 for (a, b), (c, d) in zip(xy, true_xy)) / len(true_xy))

    smoothed = [(batch.atPose2(X(i)).x(), batch.atPose2(X(i)).y()) for i in range(len(scans))]
    print(json.dumps({
        "peer": "gtsam",
        "version": importlib.metadata.version("gtsam"),
        "scans": len(scans),
        "robots": len(last),
        "landmarks": len(seen),
        "batch_lm_rms_truth_m": rms(smoothed),
        "batch_lm_seconds": batch_seconds,
        "isam2_online_rms_truth_m": rms(online),
        "isam2_seconds": isam_seconds,
    }))


if __name__ == "__main__":
    main(sys.argv[1])
