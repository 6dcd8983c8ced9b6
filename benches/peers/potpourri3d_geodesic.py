"""potpourri3d's heat-method geodesics for `bel bench geodesic --peer`.

Usage: potpourri3d_geodesic.py MESH.ply S1,S2,... [REPS]
Prints one JSON object: build_seconds (the solver's factorisation) and solve_seconds (one
distance field per source, median of REPS), the same sources bel measures.
"""
import json
import sys
import time

import potpourri3d as pp3d


def main():
    path, sources = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
    reps = int(sys.argv[3]) if len(sys.argv) > 3 else 3
    V, F = pp3d.read_mesh(path)
    builds, solves = [], []
    for _ in range(reps):
        t = time.perf_counter()
        solver = pp3d.MeshHeatMethodDistanceSolver(V, F)
        builds.append(time.perf_counter() - t)
        t = time.perf_counter()
        for s in sources:
            solver.compute_distance(s)
        solves.append(time.perf_counter() - t)
    builds.sort()
    solves.sort()
    print(json.dumps({"build_seconds": builds[len(builds) // 2], "solve_seconds": solves[len(solves) // 2]}))


if __name__ == "__main__":
    main()
