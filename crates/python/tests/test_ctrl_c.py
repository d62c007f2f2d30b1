"""Ctrl-C reaches every call: each one below, made long, is sent SIGINT
0.3 s in and must raise KeyboardInterrupt within a small part of its
length. Each runs in a child Python, so that a call that does not stop
(or waits forever, as identify on a FIFO with no writer) fails the test on
a timeout instead of hanging it, and so that work a call leaves behind
(identify, assess, a flight log: the engine has no check to stop them at)
ends with the child instead of slowing the tests after it."""

import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from conftest import ROOT

# The child: Python's own Ctrl-C handler (a process started in the
# background by a shell without job control inherits SIGINT ignored), the
# x500 suite at another control rate, then a short form of the call (once
# to warm up, once timed), "go", and the long form, which the parent
# interrupts.
CHILD = """
import copy, json, signal, sys, time
import quadtune
signal.signal(signal.SIGINT, signal.default_int_handler)
x500 = json.loads(open(sys.argv[1]).read())
gains = json.loads(open(sys.argv[2]).read())

def at(hz, substeps=2, **controller):
    d = copy.deepcopy(x500)
    d["simulation"].update(control_hz=float(hz), substeps=substeps)
    d["controller"].update(controller)
    return d

{setup}
{short}
start = time.monotonic()
{short}
print("go", time.monotonic() - start, flush=True)
start = time.monotonic()
try:
    {long}
    print("finished", time.monotonic() - start, flush=True)
except KeyboardInterrupt:
    print("interrupted", time.monotonic() - start, flush=True)
"""

SIGNAL_AFTER_S = 0.3


class Child:
    """A child Python running `code`, its output read line by line with a
    timeout (a child stuck with the GIL held says nothing more)."""

    def __init__(self, code, *args):
        self.process = subprocess.Popen(
            [sys.executable, "-c", textwrap.dedent(code), *map(str, args)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )
        self.lines = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.process.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def line(self, timeout_s, waiting_for):
        try:
            line = self.lines.get(timeout=timeout_s)
        except queue.Empty:
            line = None
        if line is None:
            self.process.kill()
            self.process.wait()
            pytest.fail(f"no {waiting_for} within {timeout_s} s: {self.process.stderr.read()}")
        return line

    def interrupt(self, timeout_s):
        """SIGINT once the child says "go", then its last line: how long
        its call took to end, and how long the short form took."""
        go = self.line(120, '"go"').split()
        assert go[:1] == ["go"], go
        time.sleep(SIGNAL_AFTER_S)
        self.process.send_signal(signal.SIGINT)
        last = self.line(timeout_s, "end of the call after Ctrl-C").split()
        self.process.wait(timeout=30)
        assert last[:1] == ["interrupted"], (last, self.process.stderr.read())
        return float(go[1]), float(last[1])


# (what, setup, a short form of the call, the long form: ten times it or
# more). The long forms take some 2 to 5 s in release on 2 cores.
CALLS = [
    (
        "simulate",
        "",
        "quadtune.simulate(at(400, substeps=40))",
        "quadtune.simulate(at(4000, substeps=80))",
    ),
    (
        "assess",
        "",
        "quadtune.assess(at(4000))",
        "quadtune.assess(at(4000, delay_s=0.04))",
    ),
    (
        "flight_log",
        "",
        "quadtune.flight_log(at(4000, substeps=10), axes=['roll'], seconds=30.0, log_hz=100.0)",
        "quadtune.flight_log(at(4000, substeps=10), axes=['roll'], seconds=300.0, log_hz=100.0)",
    ),
    (
        "Objective.evaluate",
        "short, long = quadtune.Objective(x500, 'roll'), quadtune.Objective(at(8000), 'roll')",
        "short.evaluate(gains)",
        "long.evaluate(gains)",
    ),
    (
        "Objective",
        "",
        "quadtune.Objective(at(400), 'roll')",
        "quadtune.Objective(at(8000, substeps=20), 'roll')",
    ),
]


@pytest.mark.parametrize("what, setup, short, long", CALLS, ids=[c[0] for c in CALLS])
def test_ctrl_c_stops_every_call(what, setup, short, long):
    process = Child(
        CHILD.format(setup=setup, short=short, long=long),
        ROOT / "scenarios" / "x500.json",
        ROOT / "results" / "x500-cascade-gains.json",
    )
    short_s, stopped_s = process.interrupt(timeout_s=120)
    # Within a poll of the signal, where the long form takes ten short ones
    # or more; a bound in the build's own time, as the batch's test has.
    assert stopped_s < SIGNAL_AFTER_S + max(0.5, 2 * short_s), (what, short_s, stopped_s)


# identify on a FIFO: opening it waits for a writer. On another thread the
# wait must leave this one running Python (the read is off the GIL), and
# with no writer Ctrl-C must end it. (Should the reader come to refuse what
# is not a regular file, identify raises at once instead, which is as good:
# the child says so, and the test accepts it.)
FIFO_CHILD = """
import errno, os, signal, sys, threading, time
import quadtune
signal.signal(signal.SIGINT, signal.default_int_handler)
fifo = sys.argv[1]
got = []

def read():
    try:
        quadtune.identify(fifo)
    except Exception as e:
        got.append(e)

reader = threading.Thread(target=read)
reader.start()
time.sleep(0.2)  # identify waits for a writer; a held GIL would keep this thread asleep
sum(i * i for i in range(200_000))
for _ in range(200):
    try:
        w = os.open(fifo, os.O_WRONLY | os.O_NONBLOCK)
    except OSError as e:
        if e.errno != errno.ENXIO or not reader.is_alive():
            break
        time.sleep(0.01)  # no reader yet
    else:
        os.write(w, b"not a log at all" * 100)
        os.close(w)
        break
reader.join()
print("read:", type(got[0]).__name__, str(got[0]).replace(chr(10), " "), flush=True)
print("go 0", flush=True)
start = time.monotonic()
try:
    quadtune.identify(fifo)
    print("finished", time.monotonic() - start, flush=True)
except KeyboardInterrupt:
    print("interrupted", time.monotonic() - start, flush=True)
except (OSError, ValueError) as e:
    print("interrupted", time.monotonic() - start, "(refused:", e, ")", flush=True)
"""


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs a FIFO")
def test_identify_reads_off_the_gil_and_ctrl_c_stops_it(tmp_path):
    fifo = tmp_path / "log.ulg"
    os.mkfifo(fifo)
    process = Child(FIFO_CHILD, fifo)
    # First the other thread's identify of the junk the FIFO gave, which
    # this thread wrote while identify waited.
    first = process.line(20, "identify on another thread")
    assert first.startswith("read:") and ("ValueError" in first or "OSError" in first), first
    _, stopped_s = process.interrupt(timeout_s=10)
    assert stopped_s < SIGNAL_AFTER_S + 0.5
