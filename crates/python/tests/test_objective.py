"""quadtune.Objective: the function optimize minimises on one loop, checked
against the committed gain files' claims (which `report --check` recomputes
with the command line), against itself in batches, and on bad input."""

import json
import os
import signal
import threading
import time

import numpy as np
import pytest

import quadtune
from conftest import ROOT, close, committed


@pytest.fixture(scope="module")
def pitch():
    return quadtune.Objective("flight", "pitch")


def test_evaluate_equals_the_committed_claims(pitch):
    # The criterion: the flight suite's pitch block of the committed
    # gain file, recomputed here, to 1e-12 on every figure.
    claimed = committed("flight-gains.json")["score"]["axes"]["pitch"]
    got = pitch.evaluate(committed("flight-gains.json"))
    assert close(got, claimed, 1e-12) is None
    # The same file by its path.
    by_path = pitch.evaluate(ROOT / "results" / "flight-gains.json")
    assert by_path == got


def test_evaluate_on_a_cascade_suite():
    # PX4's x500 flies the cascade: its committed roll block, recomputed.
    roll = quadtune.Objective("x500", "roll")
    assert roll.structure == "cascade"
    file = committed("x500-cascade-gains.json")
    assert close(roll.evaluate(file), file["score"]["axes"]["roll"], 1e-12) is None


def test_the_objective_at_the_tuned_gains_is_their_cost_plus_penalty():
    # What the search minimised, at the gains it found, the other loops at
    # theirs (they couple in): the claimed cost plus penalty. The box is
    # centred on the file's gains, so x0 is theirs, through log10 and back.
    file = committed("flight-gains.json")
    pitch = quadtune.Objective("flight", "pitch", gains=file)
    assert pitch.gains(pitch.x0) == pytest.approx(file["axes"]["pitch"], rel=1e-14)
    claimed = file["score"]["axes"]["pitch"]
    assert pitch(pitch.x0) == pytest.approx(claimed["cost"] + claimed["penalty"], rel=1e-9)
    # The seed's objective with the other loops at Table 2's is not that.
    seeded = quadtune.Objective("flight", "pitch")
    x = seeded.x0.copy()
    assert seeded(x) != pitch(pitch.x0)
    with pytest.raises(ValueError, match='pass structure="cascade"'):
        quadtune.Objective("flight", "pitch", gains=committed("flight-cascade-gains.json"))


def test_the_box_and_the_seed(pitch):
    assert pitch.names == ["kp", "ki", "kd", "b", "c"]
    lo, hi = pitch.bounds
    assert lo == [0.0] * 5 and hi == [1.0] * 5
    x0 = pitch.x0
    assert isinstance(x0, np.ndarray) and x0.shape == (5,)
    # The seed is the suite's pitch loop (Table 2: kp 1, ki 0.01, kd 1,
    # b = c = 1), the centre of a box two decades either way.
    seed = pitch.gains(x0)
    assert seed["kp"] == pytest.approx(1.0) and seed["ki"] == pytest.approx(0.01)
    assert seed["kd"] == pytest.approx(1.0) and (seed["b"], seed["c"]) == (1.0, 1.0)
    assert pitch.gain_bounds["kp"] == pytest.approx((0.01, 100.0))
    # The flight suite's pitch loop: a step case and a gust case, on 8 draws.
    assert pitch.rollouts_per_call == 16
    assert pitch.budget == 72000


def test_a_batch_equals_single_calls_exactly(pitch):
    rng = np.random.default_rng(3)
    X = np.vstack([pitch.x0, rng.uniform(0.3, 0.7, size=(5, 5))])
    before = pitch.rollouts
    batch = pitch.batch(X)
    assert pitch.rollouts - before == 6 * pitch.rollouts_per_call
    singles = np.array([pitch(x) for x in X])
    assert batch.dtype == np.float64 and batch.shape == (6,)
    assert np.array_equal(batch, singles)  # bit for bit
    # A list of lists is a matrix too.
    assert np.array_equal(pitch.batch(X.tolist()), batch)
    # The seed breaks Ms <= 2 on pitch (Ms 3.28): its penalty is in the value.
    claimed = committed("flight-gains.json")["score"]["axes"]["pitch"]
    assert batch[0] == pytest.approx(claimed["paper_cost"] + claimed["paper_penalty"], rel=1e-12)


@pytest.mark.parametrize(
    "x, says",
    [
        ([0.5] * 4, "expected 5 coordinates"),
        ([0.5] * 6, "expected 5 coordinates"),
        ([0.5, float("nan"), 0.5, 0.5, 0.5], "x[1] (ki) is NaN"),
        ([0.5, 0.5, 1.5, 0.5, 0.5], "x[2] (kd) = 1.5 is outside the box"),
        ([0.5, 0.5, 0.5, -0.1, 0.5], "x[3] (b) = -0.1 is outside"),
        ([0.5, 0.5, 0.5, 0.5, float("inf")], "x[4] (c) = inf is outside"),
    ],
)
def test_bad_vectors_raise_value_error(pitch, x, says):
    with pytest.raises(ValueError, match=repr_re(says)):
        pitch(x)
    with pytest.raises(ValueError, match=repr_re(says)):
        pitch.gains(x)
    if len(x) == 5:
        with pytest.raises(ValueError, match="X\\[1\\]: " + repr_re(says)):
            pitch.batch([pitch.x0, x])
    else:
        with pytest.raises(ValueError, match="X\\[0\\]: " + repr_re(says)):
            pitch.batch([x, x])
    # Rows of different lengths are not a matrix.
    with pytest.raises(ValueError):
        pitch.batch([[0.5] * 5, [0.5] * 4])


def repr_re(s):
    import re

    return re.escape(s)


def test_bad_shapes_and_types(pitch):
    with pytest.raises((ValueError, TypeError)):
        pitch([[0.5] * 5])
    with pytest.raises((ValueError, TypeError)):
        pitch.batch([0.5] * 5)
    with pytest.raises((ValueError, TypeError)):
        pitch("kp")
    with pytest.raises(TypeError):
        pitch(None)


def test_bad_construction():
    with pytest.raises(ValueError, match="an objective scores one loop"):
        quadtune.Objective("flight", "all")
    with pytest.raises(ValueError, match="unknown field `maxms`"):
        quadtune.Objective("flight", "roll", maxms=1.8)
    with pytest.raises(ValueError, match="neighbourhood"):
        quadtune.Objective("flight", "roll", neighbourhood="lots")
    with pytest.raises(ValueError, match="structure: expected pid or cascade"):
        quadtune.Objective("flight", "roll", structure="pd")
    with pytest.raises(FileNotFoundError, match="no-such-suite.json"):
        quadtune.Objective("no-such-suite.json", "roll")
    with pytest.raises(ValueError, match="suite: expected"):
        quadtune.Objective(3, "roll")
    bad = json.loads((ROOT / "scenarios" / "flight.json").read_text())
    bad["vehicle"]["mass_kg"] = -1.0
    with pytest.raises(ValueError, match="vehicle.mass_kg"):
        quadtune.Objective(bad, "roll")


def test_hostile_dicts_and_options():
    looped = {"name": "x"}
    looped["vehicle"] = looped
    with pytest.raises(ValueError, match="suite: not JSON-shaped data.*Circular reference"):
        quadtune.Objective(looped, "roll")
    nan = json.loads((ROOT / "scenarios" / "flight.json").read_text())
    nan["vehicle"]["mass_kg"] = float("nan")
    with pytest.raises(ValueError, match="suite: not JSON-shaped data.*not JSON compliant"):
        quadtune.Objective(nan, "roll")
    with pytest.raises(ValueError, match="gains: not JSON-shaped"):
        quadtune.Objective("flight", "roll", gains={"schema": object()})
    with pytest.raises(ValueError, match="max_ms: must be finite"):
        quadtune.Objective("flight", "roll", max_ms=float("inf"))
    with pytest.raises(ValueError, match="seed: expected a number, a str, a bool or None"):
        quadtune.Objective("flight", "roll", seed=[1])
    # numpy's integers and floats are numbers.
    assert quadtune.Objective("flight", "roll", seed=np.int64(3), max_ms=np.float64(1.8)).budget == 72000


def test_options_change_the_objective():
    # Without the Ms limit, Table 2's pitch loss the limit's penalty: spec
    # 4b's 100 (Ms / Ms_max - 1) for its Ms of 3.279 (the committed claim),
    # plus the step of 100 that a violated limit adds.
    strict = quadtune.Objective("flight", "pitch")
    loose = quadtune.Objective("flight", "pitch", max_ms="none")
    ms = committed("flight-gains.json")["score"]["axes"]["pitch"]["paper_ms"]
    assert strict(strict.x0) - loose(loose.x0) == pytest.approx(100 * (ms / 2 - 1) + 100, rel=1e-12)
    cascade = quadtune.Objective("flight", "pitch", structure="cascade")
    assert cascade.names == ["outer_p", "p", "i", "d", "ff"]


def test_the_limits_hold_where_the_search_holds_them():
    # optimize's default search (cmaes+nm) holds Ms <= 2 on the loops of the
    # star of the uncertainty box too (each parameter alone at an end of its
    # range), not only on the 8 draws' (a loop fitted to Ms 2 on the draws
    # alone can be over it where they leave the box open); so does its
    # objective. This point (pycma's best on altitude against an objective
    # that held Ms on the draws alone) has Ms 2.0000 on the draws and just
    # over 2 on the star: the default objective has
    # the limit's penalty, Nelder-Mead's alone (method="nm", flying the
    # draws only) has none, and its score block (on the draws) none.
    x = [0.62186883, 0.71942374, 0.5590861, 0.64334137, 0.98739683]
    staged = quadtune.Objective("flight", "altitude")
    plain = quadtune.Objective("flight", "altitude", method="nm")
    assert staged.x0.tolist() == plain.x0.tolist()
    assert 100.0 < staged(x) - plain(x) < 100.01  # the step of 100, Ms barely over
    file = committed("flight-gains.json")
    file["axes"]["altitude"] = staged.gains(x)
    block = staged.evaluate(file)
    assert block["penalty"] == 0.0 and block["ms"] <= 2.0
    assert block["cost"] == pytest.approx(plain(x), rel=1e-12)


def test_coordinates_invert_gains(pitch):
    rng = np.random.default_rng(5)
    for x in rng.uniform(0.0, 1.0, size=(4, 5)):
        assert np.allclose(pitch.coordinates(pitch.gains(x)), x, rtol=0, atol=1e-12)
    # A gain file's loop, in a box centred on it: its coordinates are x0.
    file = committed("flight-gains.json")
    tuned = quadtune.Objective("flight", "pitch", gains=file)
    assert np.allclose(tuned.coordinates(file["axes"]["pitch"]), tuned.x0, atol=1e-12)
    g = pitch.gains(pitch.x0)
    with pytest.raises(ValueError, match=r"gains: kp = 1000.0 is outside the box \[0.01"):
        pitch.coordinates(dict(g, kp=1000.0))
    with pytest.raises(ValueError, match="gains: n = 50.0, but this objective holds it at 100.0"):
        pitch.coordinates(dict(g, n=50.0))
    with pytest.raises(ValueError, match="gains: not one loop's gains"):
        pitch.coordinates({"kp": 1.0})
    cascade = committed("flight-cascade-gains.json")["axes"]["pitch"]
    with pytest.raises(ValueError, match="a cascade loop's, but this objective tunes a pid loop"):
        pitch.coordinates(cascade)


def test_a_scenario_dict_is_the_file():
    as_dict = json.loads((ROOT / "scenarios" / "flight.json").read_text())
    a = quadtune.Objective(as_dict, "yaw")
    b = quadtune.Objective("flight", "yaw")
    assert a(a.x0) == b(b.x0)


def test_the_gil_is_released_while_it_flies(pitch):
    # A batch of some seconds on another thread, and on this one a piece of
    # Python work that must end while the batch still flies. Counting this
    # thread's loops while the batch runs would not do: CPython hands the
    # GIL over every 5 ms, and this thread loops thousands of times before
    # the other even starts the batch, GIL held or not.
    X = np.tile(pitch.x0, (200, 1))
    started = threading.Event()
    ended = []

    def fly():
        started.set()
        pitch.batch(X)
        ended.append(time.monotonic())

    worker = threading.Thread(target=fly)
    worker.start()
    started.wait()
    time.sleep(0.1)  # the batch is under way; a held GIL would keep this thread asleep
    sum(i * i for i in range(200_000))
    worked = time.monotonic()
    worker.join()
    assert ended and worked < ended[0], "this thread ran no Python while the batch flew"


def test_ctrl_c_cuts_only_the_call_it_interrupts(pitch):
    # Ctrl-C reaches the main thread's call, and no other: a batch flying
    # on another thread meanwhile returns its real values (not the +inf of
    # a rollout cut short), and calls begun meanwhile on a third thread
    # neither are cut nor clear the interrupt.
    value = pitch(pitch.x0)
    start = time.monotonic()
    pitch.batch(np.tile(pitch.x0, (100, 1)))
    whole = 40 * (time.monotonic() - start)
    others = {}

    def batch():
        others["batch"] = pitch.batch(np.tile(pitch.x0, (200, 1)))

    quit_singles = threading.Event()
    singles = []

    def single_calls():
        while not quit_singles.is_set():
            singles.append(pitch(pitch.x0))

    threads = [threading.Thread(target=batch), threading.Thread(target=single_calls)]
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        for t in threads:
            t.start()
        timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
        start = time.monotonic()
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            pitch.batch(np.tile(pitch.x0, (4_000, 1)))  # 40 times the calibration
        elapsed = time.monotonic() - start
    finally:
        quit_singles.set()
        for t in threads:
            t.join()
        signal.signal(signal.SIGINT, previous)
    assert elapsed < whole / 4
    assert "batch" in others and np.all(others["batch"] == value)
    assert singles and all(v == value for v in singles)


def test_ctrl_c_stops_a_long_batch(pitch):
    # A hundredth of the batch, timed on this machine and build: a SIGINT
    # 0.3 s into the whole must end it within that much more (a bound in
    # the build's own time, not in seconds). Stopping at the rollouts alone
    # would not do: the whole batch's margins, worked out before them,
    # took 17 s, 4.5 hundredths, on 2 cores.
    start = time.monotonic()
    pitch.batch(np.tile(pitch.x0, (200, 1)))
    hundredth = time.monotonic() - start
    X = np.tile(pitch.x0, (20_000, 1))  # some 320,000 rollouts: minutes
    # Python's own Ctrl-C handler, whatever this process inherited: one
    # started in the background by a shell without job control ignores
    # SIGINT, and Python then keeps ignoring it.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        timer = threading.Timer(0.3, lambda: os.kill(os.getpid(), signal.SIGINT))
        start = time.monotonic()
        timer.start()
        with pytest.raises(KeyboardInterrupt):
            pitch.batch(X)
        assert time.monotonic() - start < 0.3 + hundredth
    finally:
        signal.signal(signal.SIGINT, previous)
    # And the objective still works afterwards.
    assert pitch(pitch.x0) == pitch.batch([pitch.x0])[0]


def test_it_does_not_pickle(pitch):
    import pickle

    with pytest.raises(TypeError, match="cannot be pickled"):
        pickle.dumps(pitch)
