"""simulate, optimize, assess, identify and flight_log: each the command of
its name as data, checked against the spec's numbers, physics and the
command line's own files."""

import json

import numpy as np
import pytest

import quadtune
from conftest import ROOT, close, committed


def test_simulate_the_paper_suite():
    report = quadtune.simulate("paper")
    # Spec 4b: the paper gains' costs on the paper suite.
    costs = {a: report["axes"][a]["cost"] for a in report["axes"]}
    for axis, cost in {"roll": 4.741, "pitch": 4.285, "yaw": 6.243, "altitude": 11.805}.items():
        assert costs[axis] == pytest.approx(cost, abs=5e-4), axis
    assert [c["name"] for c in report["cases"]] == ["roll-step", "pitch-step", "yaw-step", "altitude-step"]
    for case in report["cases"]:
        tr = case["trajectory"]
        assert list(tr)[:4] == ["t", "x", "y", "z"] and list(tr)[-1] == "r33"
        n = len(tr["t"])
        assert all(isinstance(v, np.ndarray) and v.shape == (n,) for v in tr.values())
        # 10 s at the paper's 1 kHz loop, t = 0 and every period after it.
        assert n == 10_001 and tr["t"][-1] == pytest.approx(10.0)
        assert np.all(np.diff(tr["t"]) > 0)
        # The attitude's rotation matrix (eq. 1) is a rotation, and its
        # r33 is cos(roll) cos(pitch).
        R = np.stack([tr[f"r{i}{j}"] for i in (1, 2, 3) for j in (1, 2, 3)], axis=-1).reshape(n, 3, 3)
        assert np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)
        assert np.allclose(tr["r33"], np.cos(tr["roll"]) * np.cos(tr["pitch"]), atol=1e-12)


def test_simulate_one_case_with_a_gain_file():
    tuned = quadtune.simulate("paper", gains=ROOT / "results" / "paper-gains.json", case="roll-step")
    (case,) = tuned["cases"]
    file = committed("paper-gains.json")
    # The gain file's nominal roll step, as optimize claimed it.
    assert case["axes"]["roll"]["cost"] == pytest.approx(file["score"]["axes"]["roll"]["step"]["nominal"], rel=1e-12)
    tr = case["trajectory"]
    # The roll step of 0.2 rad (spec section 6), reached and held.
    assert tr["ref_roll"][-1] == pytest.approx(0.2)
    assert abs(tr["roll"][-1] - 0.2) < 0.02 * 0.2
    with pytest.raises(ValueError, match="no case \"nope\""):
        quadtune.simulate("paper", case="nope")
    with pytest.raises(ValueError, match="gains"):
        quadtune.simulate("paper", gains={"schema": "quadtune.gains/1"})


def test_optimize_writes_the_gain_file_optimize_writes():
    seen = []
    file = quadtune.optimize("paper", axis="roll", budget=600, seed=1, progress=lambda *a: seen.append(a))
    assert file["schema"] == "quadtune.gains/1" and file["tuned"] == ["roll"]
    assert file["provenance"]["scenario"] == "built-in paper suite"
    assert file["provenance"]["seed"] == 1 and file["provenance"]["budget"] == 600
    # The progress callback heard the search, its rollouts counting up.
    assert seen and all(axis == "roll" for axis, _, _ in seen)
    rollouts = [r for _, r, _ in seen]
    assert rollouts == sorted(rollouts) and 0 < rollouts[-1] <= 600
    # Its claims are the objective's: scored again, to 1e-12.
    roll = quadtune.Objective("paper", "roll")
    assert close(roll.evaluate(file), file["score"]["axes"]["roll"], 1e-12) is None
    # The same seed gives the same file.
    again = quadtune.optimize("paper", axis="roll", budget=600, seed=1)
    assert again == file
    # It is a gain file the command line reads: round-trips through JSON.
    assert json.loads(json.dumps(file)) == file


def test_optimize_refuses_bad_options():
    with pytest.raises(ValueError, match="budget: must be at least 1 rollout"):
        quadtune.optimize("paper", axis="roll", budget=0)
    with pytest.raises(ValueError, match="method: expected nm, pso"):
        quadtune.optimize("paper", axis="roll", method="annealing")
    with pytest.raises(ValueError, match="unknown axis"):
        quadtune.optimize("paper", axis="heave")
    with pytest.raises(ValueError, match="progress: expected a callable"):
        quadtune.optimize("paper", axis="roll", progress=3)
    with pytest.raises(TypeError):
        quadtune.Objective("paper", "roll", axis="pitch")


def test_assess():
    paper = quadtune.assess("paper")
    assert paper["stable"] is True and paper["scenario"] == "built-in paper suite"
    tuned = quadtune.assess("flight", gains=committed("flight-gains.json"))
    # The committed file's assessment section is this, as optimize wrote it.
    claimed = committed("flight-gains.json")["assessment"]
    assert tuned["stable"] == claimed["stable"]
    for axis in ("roll", "pitch", "yaw", "altitude"):
        assert tuned["axes"][axis]["ms"] == pytest.approx(claimed["axes"][axis]["ms"], rel=1e-12)


def test_identify_a_simulated_flight(tmp_path):
    log = tmp_path / "x500-roll.ulg"
    log.write_bytes(quadtune.flight_log("x500", axes=["roll"], seconds=10.0))
    plant = quadtune.identify(log, axes=["roll"])
    assert plant["schema"] == "quadtune.plant/1"
    roll = plant["axes"]["roll"]
    assert roll["trusted"] is True, roll
    assert roll["fit_pct"] > 90
    # PX4's x500 at 400 Hz with its 4 ms pipeline (spec 7g).
    assert plant["rate_hz"] == pytest.approx(400.0)
    assert roll["delay_s"] == pytest.approx(0.005, abs=0.0026)
    # The log cut at 60 %: identified as far as it goes, with a warning.
    cut = tmp_path / "cut.ulg"
    data = log.read_bytes()
    cut.write_bytes(data[: len(data) * 6 // 10])
    with pytest.warns(UserWarning, match="cut short"):
        quadtune.identify(cut, axes=["roll"])


def test_identify_refuses_what_it_cannot_identify(tmp_path):
    with pytest.raises(ValueError, match="below the 100 Hz a rate loop needs"):
        quadtune.identify(ROOT / "tests" / "data" / "ulog" / "sample.ulg")
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"not a log at all" * 100)
    with pytest.raises(ValueError, match="not a readable ULog"):
        quadtune.identify(junk)
    with pytest.raises(FileNotFoundError):
        quadtune.identify(tmp_path / "missing.ulg")
    # A directory is refused, its path named once.
    with pytest.raises(ValueError, match="not a regular file") as e:
        quadtune.identify(tmp_path)
    assert str(e.value).count(str(tmp_path)) == 1, str(e.value)
    with pytest.raises(ValueError, match="axes: expected roll, pitch or yaw"):
        quadtune.identify(junk, axes=["altitude"])
    with pytest.raises(ValueError, match="seconds: must be in"):
        quadtune.flight_log("x500", seconds=-1.0)
    with pytest.raises(ValueError, match="cascade"):
        quadtune.flight_log("paper")
