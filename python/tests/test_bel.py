"""The Python module against the ``bel`` CLI and against pyAgrum, on the bundled data."""

import json
import math
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest

import bel

ROOT = Path(__file__).resolve().parents[2]
NETS = ROOT / "data" / "bayesian-networks"


def cli():
    """The bel binary of this checkout (BEL_BIN, else target/release, else target/debug)."""
    for candidate in [os.environ.get("BEL_BIN"), ROOT / "target/release/bel", ROOT / "target/debug/bel"]:
        if candidate and Path(candidate).exists():
            return str(candidate)
    pytest.fail("no bel binary: cargo build --release first (or set BEL_BIN)")


def run_cli(*args):
    out = subprocess.run([cli(), *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout


def close(a, b, tol):
    """Nested dicts of numbers equal within tol."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(close(a[k], b[k], tol) for k in a)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return abs(a - b) <= tol
    return a == b


def test_infer_is_the_clis_answer():
    for net, evidence in [("asia.bif", {"xray": "yes", "smoke": "yes"}), ("alarm.bif", {"HR": "HIGH"})]:
        mine = bel.infer(str(NETS / net), evidence)
        flags = ",".join(f"{k}={v}" for k, v in evidence.items())
        theirs = json.loads(run_cli("infer", NETS / net, "--evidence", flags))
        assert close(mine, theirs, 1e-12), (net, mine, theirs)


def test_a_clg_network_answers_with_its_moments():
    path = NETS / "clg" / "incinerator.json"
    mine = bel.infer(str(path))
    theirs = json.loads(run_cli("infer", path))
    assert close(mine, theirs, 1e-12)
    assert mine["continuous"], "a CLG network has continuous nodes"


def test_marginals_agree_with_pyagrum():
    gum = pytest.importorskip("pyagrum")
    for net, evidence in [("alarm.bif", {"HR": "HIGH", "SAO2": "LOW"}), ("insurance.bif", {"Age": "Adolescent", "DrivQuality": "Poor"})]:
        mine = bel.infer(str(NETS / net), evidence)
        bn = gum.loadBN(str(NETS / net))
        ie = gum.LazyPropagation(bn)
        ie.setEvidence(evidence)
        ie.makeInference()
        # pyAgrum's BIF reader rounds CPT entries by up to 3e-8.
        assert abs(math.log(ie.evidenceProbability()) - mine["log_prob_evidence"]) < 1e-5
        for name, states in mine["marginals"].items():
            posterior = ie.posterior(name)
            labels = list(bn.variable(name).labels())
            for s, p in states.items():
                assert abs(posterior[labels.index(s)] - p) < 1e-6, (net, name, s)


def test_a_batch_equals_its_cases_one_by_one():
    net = bel.Network(str(NETS / "alarm.bif"))
    rng = np.random.default_rng(7)
    cards = [len(states) for _, states in net.variables]
    evidence = np.full((40, len(cards)), -1, dtype=np.int64)
    for i in range(40):
        for v in rng.choice(len(cards), size=4, replace=False):
            evidence[i, v] = rng.integers(cards[v])
    marginals, log_p = net.infer_batch(evidence, backend="cpu")
    assert marginals.shape == (40, len(cards), max(cards)) and log_p.shape == (40,)
    names = [n for n, _ in net.variables]
    for i in range(0, 40, 7):
        one = net.infer({names[v]: net.variables[v][1][s] for v, s in enumerate(evidence[i]) if s >= 0})
        assert abs(one["log_prob_evidence"] - log_p[i]) < 1e-9
        for v, (name, states) in enumerate(net.variables):
            assert np.allclose([one["marginals"][name][s] for s in states], marginals[i, v, : len(states)], atol=1e-12)


def test_bad_input_raises_the_clis_message():
    with pytest.raises(bel.BelError) as e:
        bel.infer(str(NETS / "asia.bif"), {"xray": "maybe"})
    out = subprocess.run([cli(), "infer", NETS / "asia.bif", "--evidence", "xray=maybe"], capture_output=True, text=True)
    assert out.returncode != 0
    assert str(e.value) in out.stderr
    with pytest.raises(bel.BelError, match="no such file|No such file|cannot read|not found"):
        bel.Network(str(NETS / "missing.bif"))
    with pytest.raises(bel.BelError):
        bel.Network(str(NETS / "alarm.bif")).infer_batch(np.zeros((2, 3), dtype=np.int64))


def test_a_softmax_sensor_is_sampled_and_tracked_as_the_cli_does(tmp_path):
    # The float switch's reading is a discrete column after the 2TBN's: sampled, tracked from
    # arrays and from the CLI's CSV of the same seed, with the same marginals.
    model = NETS / "dbn" / "float_switch.json"
    run = bel.sample(str(model), 30, seed=4, observed_only=True)
    assert run["discrete_names"] == ["Leak", "HighSwitch"]
    assert (run["discrete"][:, 0] == -1).all() and np.isin(run["discrete"][:, 1], [0, 1]).all()
    batch = bel.track_runs(str(model), run["discrete"][None], run["continuous"][None], method="exact")
    assert batch["marginals"].shape == (1, 30, 1, 2)
    obs = tmp_path / "obs.csv"
    obs.write_text(run_cli("sample", model, "--steps", "30", "--seed", "4"))
    tracks = bel.track(str(model), str(obs), method="exact")
    assert np.abs(batch["marginals"][0] - tracks[0]["marginals"]).max() < 1e-12
    assert abs(batch["log_likelihood"][0] - tracks[0]["log_likelihood"]) < 1e-9
    # The switch read at every step: its distribution is its reading.
    sensors = tracks[0]["sensors"]
    assert sensors.shape == (30, 1, 2)
    assert (sensors[np.arange(30), 0, run["discrete"][:, 1]] == 1.0).all()


def test_hybrid_tracking_is_the_clis(tmp_path):
    model = NETS / "dbn" / "two_tanks.json"
    obs = tmp_path / "obs.csv"
    obs.write_text(run_cli("sample", model, "--steps", "8", "--sequences", "2", "--seed", "4"))
    tracks = bel.track(str(model), str(obs), method="hybrid:5")
    out = tmp_path / "out"
    run_cli("track", model, obs, "--method", "hybrid:5", "--out", out)
    rows = [line.split(",") for line in (out / "posteriors.csv").read_text().splitlines()[1:]]
    assert len(tracks) == 2
    variables = [name for name in json.loads(model.read_text())["variables"]]
    for seq, step, var, state, p, *_ in rows:
        if state == "fault":
            names = [v["name"] for v in variables]
            assert abs(tracks[int(seq)]["marginals"][int(step), names.index(var), 1] - float(p)) < 1e-12
    assert tracks[0]["means"].shape == (8, 4)


def test_a_dbn_tracks_like_the_cli(tmp_path):
    obs = tmp_path / "obs.csv"
    obs.write_text(run_cli("sample", "bat", "--steps", "30", "--seed", "2"))
    out = tmp_path / "out"
    run_cli("track", "bat", obs, "--method", "bk:ff", "--out", out)
    mine = bel.track("bat", str(obs), method="bk:ff")[0]
    assert mine["marginals"].shape[:2] == (30, 28)
    assert np.allclose(mine["marginals"].sum(axis=2), 1.0)
    cli_metrics = json.loads((out / "metrics.json").read_text())
    assert abs(cli_metrics["log_likelihood"] - mine["log_likelihood"]) < 1e-9


def test_samples_are_the_clis_draws(tmp_path):
    model = NETS / "dbn" / "two_tanks.json"
    out = tmp_path / "all.csv"
    out.write_text(run_cli("sample", model, "--all", "--steps", "6", "--seed", "3"))
    lines = out.read_text().splitlines()
    header, rows = lines[0].split(","), [line.split(",") for line in lines[1:]]
    mine = bel.sample(str(model), 6, seed=3)
    assert mine["discrete"].shape == (6, 5) and mine["continuous"].shape == (6, 4)
    for t, row in enumerate(rows):
        for c, name in enumerate(mine["continuous_names"]):
            assert float(row[header.index(name)]) == mine["continuous"][t, c]
        states = json.loads(model.read_text())["variables"]
        for v, name in enumerate(mine["discrete_names"]):
            assert row[header.index(name)] == states[v]["states"][mine["discrete"][t, v]]
    bat = bel.sample("bat", 10, seed=2)
    assert bat["discrete"].shape == (10, 28) and "continuous" not in bat


def test_learning_is_the_clis(tmp_path):
    obs = tmp_path / "obs.csv"
    obs.write_text(run_cli("sample", "water", "--steps", "60", "--sequences", "3", "--seed", "5"))
    learned = tmp_path / "learned"
    run_cli("learn", "water", obs, "--out", learned, "--iterations", "20")
    cli = json.loads((learned / "metrics.json").read_text())
    mine = bel.learn("water", str(obs), iterations=20)
    assert mine["sequences"] == cli["sequences"] == 3
    assert np.allclose(mine["log_likelihood"], cli["log_likelihood"], rtol=0, atol=1e-9)
    assert json.loads(mine["model"])["variables"] == json.loads((learned / "learned.json").read_text())["variables"]
    with pytest.raises(bel.BelError, match="hybrid"):
        bel.learn(str(NETS / "dbn" / "two_tanks.json"), str(obs))
    # Boyen-Koller E-steps and structural EM, each as the CLI runs them.
    bk = tmp_path / "bk"
    run_cli("learn", "water", obs, "--out", bk, "--iterations", "5", "--e-step", "bk:ff")
    mine = bel.learn("water", str(obs), iterations=5, e_step="bk:ff")
    assert np.allclose(mine["log_likelihood"], json.loads((bk / "metrics.json").read_text())["log_likelihood"], rtol=0, atol=1e-9)
    full = tmp_path / "full.csv"
    full.write_text(run_cli("sample", "water", "--all", "--steps", "60", "--sequences", "5", "--seed", "5", "--missing", "0.2"))
    structure = tmp_path / "structure"
    run_cli("learn", "water", full, "--structure", "--max-parents", "5", "--out", structure)
    cli = json.loads((structure / "metrics.json").read_text())
    mine = bel.learn("water", str(full), structure=True, max_parents=5)
    assert abs(mine["score"] - cli["score_value"]) <= 1e-9 * abs(cli["score_value"])
    assert (mine["prior_shd"], mine["transition_shd"]) == (cli["prior_structural_hamming_distance"], cli["transition_structural_hamming_distance"])
    assert json.loads(mine["model"])["variables"] == json.loads((structure / "learned.json").read_text())["variables"]
    with pytest.raises(bel.BelError, match="e_step"):
        bel.learn("water", str(obs), online=True, e_step="bk")


def test_registration_is_the_clis(tmp_path):
    meshes = ROOT / "data" / "registration" / "meshes" / "finger"
    out = tmp_path / "reg"
    run_cli("register", meshes / "finger0.ply", meshes / "finger1.ply", "--samples", "100", "--backend", "cpu", "--out", out)
    mine = bel.register(str(meshes / "finger0.ply"), str(meshes / "finger1.ply"), samples=100, backend="cpu")
    rows = [line.split(",") for line in (out / "correspondences.csv").read_text().splitlines()[1:]]
    assert len(rows) == len(mine["correspondence"]) == mine["deformed"].shape[0]
    for model_vertex, scan_vertex in rows:
        assert mine["correspondence"][int(model_vertex)] == (int(scan_vertex) if scan_vertex else -1)
    metrics = json.loads((out / "metrics.json").read_text())
    assert abs(metrics["energy"] - mine["energy"]) <= 1e-9 * max(1.0, abs(metrics["energy"]))
    assert mine["completed_faces"].shape[1] == 3 and mine["completed"].shape[1] == 3


def test_slam_returns_arrays_and_the_clis_error():
    r = bel.slam("sim:1", algo="ekf", scans=150, backend="cpu")
    assert r["trajectory"].shape == (150, 4) and r["landmarks"].shape[1] == 2
    assert r["rms_truth_m"] is not None and r["rms_truth_m"] < 1.0
    with pytest.raises(bel.BelError, match="integer seed"):
        bel.slam("sim:x")


def test_robots_map_one_field_together_and_fastslam_refuses_them():
    r = bel.slam("robots:2:1", algo="ekf", scans=300, backend="cpu")
    assert r["trajectory"].shape == (300, 4) and r["scans"] == 300
    assert list(r["robots"][:4]) == [0, 1, 0, 1] and sum(r["robots"]) == 150
    assert r["rms_truth_m"] is not None and r["rms_truth_m"] < 0.5
    thin = bel.slam("robots:2:1", algo="tjtf", scans=300, backend="cpu")
    assert thin["rms_truth_m"] < 1.0
    with pytest.raises(bel.BelError, match="one robot"):
        bel.slam("robots:2:1", algo="fastslam2", scans=10)


def test_the_thin_junction_tree_filter_with_a_wide_width_is_the_ekf():
    ekf = bel.slam("sim:1", algo="ekf", scans=150, backend="cpu")
    wide = bel.slam("sim:1", algo="tjtf:width=100000", scans=150, backend="cpu")
    assert np.abs(ekf["trajectory"] - wide["trajectory"]).max() < 1e-9
    thin = bel.slam("sim:1", algo="tjtf:width=4", scans=150, backend="cpu")
    assert thin["landmarks"].shape == ekf["landmarks"].shape and thin["rms_truth_m"] < 2.0
    with pytest.raises(bel.BelError, match="width"):
        bel.slam("sim:1", algo="tjtf:width=2")


def test_quadrature_integrates_the_standard_normal():
    points, weights = bel.quadrature("gh:5", 2)
    assert points.shape == (25, 2) and abs(weights.sum() - 1.0) < 1e-12
    assert abs((weights * points[:, 0] ** 2).sum() - 1.0) < 1e-12
    assert abs((weights * points[:, 0] ** 4).sum() - 3.0) < 1e-10
    with pytest.raises(bel.BelError, match="unknown rule"):
        bel.quadrature("gh:0", 2)


def test_threads_run_bel_at_once():
    net = bel.Network(str(NETS / "alarm.bif"))
    results = []
    threads = [threading.Thread(target=lambda: results.append(net.infer({"HR": "LOW"}))) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 4 and all(r == results[0] for r in results)


def test_network_sample_equals_the_cli_and_learn_recovers_the_tables(tmp_path):
    net = bel.Network(str(NETS / "asia.bif"))
    data = net.sample(20000, seed=2, missing=0.3)
    assert data.shape == (20000, 8) and data.dtype == np.int64
    assert abs((data == -1).mean() - 0.3) < 0.01
    # The CLI's cases for the same seed, by state name.
    path = tmp_path / "cases.csv"
    path.write_text(run_cli("sample", NETS / "asia.bif", "--cases", 50, "--seed", 2, "--missing", 0.3))
    names = net.variables
    rows = [line.split(",") for line in path.read_text().splitlines()]
    assert rows[0] == [n for n, _ in names]
    for i, row in enumerate(rows[1:]):
        want = [-1 if cell == "" else names[v][1].index(cell) for v, cell in enumerate(row)]
        assert list(data[i]) == want
    learned, ll = net.learn(data, start="uniform")
    assert len(ll) > 2 and np.all(np.diff(ll) >= -1e-9 * abs(ll[0]))
    truth, got = net.infer()["marginals"], learned.infer()["marginals"]
    for v, states in truth.items():
        for s, p in states.items():
            assert abs(got[v][s] - p) < 0.015, (v, s)
    with pytest.raises(bel.BelError):
        net.learn(data[:, :3])
    with pytest.raises(bel.BelError):
        bel.Network(str(NETS / "clg" / "incinerator.json")).sample(3)


def test_articulate_finds_the_fingers_parts_and_refuses_one_mesh():
    d = str(ROOT / "data" / "registration" / "meshes" / "finger") + "/"
    r = bel.articulate([d + "finger0.ply", d + "finger1.ply", d + "finger_var.ply"], parts=4, backend="cpu")
    assert r["parts"] == 4 and r["labels"].shape == (2046,) and set(r["labels"]) == {0, 1, 2, 3}
    assert r["rotations"].shape == (4, 3, 3, 3) and r["translations"].shape == (4, 3, 3)
    # Each motion is a rotation, the rest pose's the identity.
    for p in range(4):
        for i in range(3):
            rot = r["rotations"][p, i]
            assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-9) and np.linalg.det(rot) > 0
        assert np.allclose(r["rotations"][p, 0], np.eye(3))
    assert r["rms"][0] == 0.0 and r["rms"][1] < 0.01 and len(r["joints"]) >= 3
    with pytest.raises(bel.BelError, match="at least 2 meshes"):
        bel.articulate([d + "finger0.ply"])


def test_object_map_of_the_office_finds_doors_that_moved():
    r = bel.object_map(["sim:2"], backend="cpu")
    assert r["segments"].shape[1] == 4 and len(r["classes"]) == r["segments"].shape[0]
    assert r["score"]["door_recall_moved"] >= 0.8 and r["score"]["wall_precision"] >= 0.8
    assert any(d["moved"] for d in r["doors"])
    plain = bel.object_map(["sim:2"], appearance=False, backend="cpu")
    assert plain["score"]["door_recall_never_moved"] < r["score"]["door_recall_never_moved"]
    with pytest.raises(bel.BelError, match="seed"):
        bel.object_map(["sim:x"])


def tank_runs(runs, steps):
    """``runs`` seeded runs of the two tanks as a tracker sees them, stacked."""
    model = str(NETS / "dbn" / "two_tanks.json")
    samples = [bel.sample(model, steps, seed=50 + r, observed_only=True) for r in range(runs)]
    return model, np.stack([s["discrete"] for s in samples]), np.stack([s["continuous"] for s in samples]), samples[0]


def test_runs_as_arrays_track_as_their_csv(tmp_path):
    model, discrete, continuous, first = tank_runs(3, 12)
    assert (discrete == -1).all() and np.isnan(continuous[:, :, :2]).all() and np.isfinite(continuous[:, :, 2:]).all()
    header = ["sequence"] + first["continuous_names"][2:]
    lines = [",".join(header)]
    for r in range(3):
        for t in range(12):
            lines.append(",".join([str(r)] + [repr(float(x)) for x in continuous[r, t, 2:]]))
    csv = tmp_path / "runs.csv"
    csv.write_text("\n".join(lines) + "\n")
    for method in ["hybrid:5", "rbpf:40"]:
        batch = bel.track_runs(model, discrete, continuous, method=method, backend="cpu", seed=3)
        assert batch["marginals"].shape == (3, 12, 5, 2) and batch["means"].shape == (3, 12, 4)
        tracks = bel.track(model, str(csv), method=method, backend="cpu", seed=3)
        for r, t in enumerate(tracks):
            assert np.array_equal(batch["marginals"][r], t["marginals"]), method
            assert np.array_equal(batch["means"][r], t["means"]) and batch["log_likelihood"][r] == t["log_likelihood"]
    discrete[1, 4, 0] = 2
    with pytest.raises(bel.BelError, match="run 1: step 4: state 2 of Pump is out of range"):
        bel.track_runs(model, discrete, continuous)
    with pytest.raises(bel.BelError, match="the model has 5 discrete and 4 continuous"):
        bel.track_runs(model, discrete[:, :, :3], continuous)
