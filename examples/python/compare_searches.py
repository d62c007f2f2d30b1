"""quadtune's default search against pycma and SciPy's differential
evolution on the same objective (quadtune.Objective), the same number of
rollouts, the same seeds: per loop, the objective reached (cost plus
penalties: median / worst / best over the seeds) and the mean wall time. What
docs/python.md tabulates:

    python examples/python/compare_searches.py --out compared.json
    python examples/python/compare_searches.py --table compared.json   # again, from the file

Needs `pip install ./crates/python cma scipy`. Every optimiser's batches
are scored in parallel on every core by Objective.batch; quadtune's search
counts the rollouts it asks for, flown or spared (a candidate already worse
than its comparison point stops early), the others fly every one.
"""

import argparse
import json
import statistics
import sys
import time

import cma
import numpy as np
from scipy.optimize import differential_evolution

import quadtune


def by_quadtune(suite, axis, f, budget, seed):
    file = quadtune.optimize(suite, axis=axis, seed=seed, budget=budget)
    # Its result on the objective the others get (the file's own claims
    # hold the limits on the draws alone), and where its Nelder-Mead on
    # every draw, which minimises that objective, left it before the joint
    # pass (a fifth of the budget, on the mean plus the worst over the
    # widened draws) moved the gains on.
    (nm,) = [s for s in file["convergence"][axis] if s["stage"].startswith("nm on all")]
    return (f(f.coordinates(file["axes"][axis])), file["provenance"]["evaluations"],
            {"before_joint_pass": nm["best"][-1][1]})


def by_pycma(suite, axis, f, budget, seed):
    calls = budget // f.rollouts_per_call
    es = cma.CMAEvolutionStrategy(
        f.x0, 0.25, {"bounds": list(f.bounds), "seed": seed, "maxfevals": calls, "verbose": -9}
    )
    best = np.inf
    # Whole generations only, within the budget (pycma checks maxfevals after one).
    while not es.stop() and es.countevals + es.popsize <= calls:
        X = np.clip(es.ask(), 0.0, 1.0)
        values = f.batch(X)
        es.tell(X, values.tolist())
        best = min(best, values.min())
    return best, es.countevals * f.rollouts_per_call, {}


def by_scipy_de(suite, axis, f, budget, seed):
    d, popsize = len(f.names), 15
    calls = budget // f.rollouts_per_call
    maxiter = calls // (popsize * d) - 1  # the initial population is a generation
    best = [np.inf, 0]

    def batch(X):  # vectorized: X is (d, S)
        values = f.batch(np.clip(X.T, 0.0, 1.0))
        best[0] = min(best[0], values.min())
        best[1] += len(values) * f.rollouts_per_call
        return values

    differential_evolution(
        batch, list(zip(*f.bounds)), x0=f.x0, popsize=popsize, maxiter=maxiter, tol=0, atol=0,
        seed=seed, polish=False, vectorized=True, updating="deferred",
    )
    return best[0], best[1], {}


METHODS = {"quadtune (cmaes+nm)": by_quadtune, "pycma": by_pycma, "scipy DE": by_scipy_de}


def table(axes, runs):
    """The markdown table: per loop and method, the objective's median,
    worst and best over the seeds, and the mean wall time."""
    methods = list(dict.fromkeys(r["method"] for r in runs))
    lines = [f"| loop | {' | '.join(methods)} |", f"|---|{'---|' * len(methods)}"]
    for axis in axes:
        cells = []
        for method in methods:
            mine = [r for r in runs if r["axis"] == axis and r["method"] == method]
            v = [r["objective"] for r in mine]
            s = statistics.mean(r["seconds"] for r in mine)
            cells.append(f"{statistics.median(v):.3f} / {max(v):.3f} / {min(v):.3f} ({s:.1f} s)")
        lines.append(f"| {axis} | {' | '.join(cells)} |")
    before = [r for r in runs if "before_joint_pass" in r]
    if before:
        lines.append("")
        lines.append("quadtune before its joint pass (median / worst / best): " + "; ".join(
            "{}: {:.3f} / {:.3f} / {:.3f}".format(axis, statistics.median(v), max(v), min(v))
            for axis in axes
            for v in [[r["before_joint_pass"] for r in before if r["axis"] == axis]] if v))
    return "\n".join(lines)


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suite", default="flight")
    p.add_argument("--axes", default="roll,pitch,yaw,altitude")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--budget", type=int, default=18000, help="rollouts per loop and run")
    p.add_argument("--out", help="write every run's figures here as JSON")
    p.add_argument("--methods", default=",".join(METHODS), help="which searches, by name")
    p.add_argument("--table", metavar="JSON", help="only print the table of an earlier --out")
    args = p.parse_args()
    if args.table:
        with open(args.table) as f:
            runs = json.load(f)["runs"]
        print(table(list(dict.fromkeys(r["axis"] for r in runs)), runs))
        return
    runs = []
    for axis in args.axes.split(","):
        f = quadtune.Objective(args.suite, axis)
        for seed in range(1, args.seeds + 1):
            for method in args.methods.split(","):
                search = METHODS[method]
                start = time.perf_counter()
                value, rollouts, more = search(args.suite, axis, f, args.budget, seed)
                seconds = time.perf_counter() - start
                runs.append(dict(axis=axis, method=method, seed=seed, objective=float(value),
                                 rollouts=rollouts, seconds=seconds, **more))
                print(f"{axis:9} {method:20} seed {seed}: {value:10.4f} {rollouts:6} rollouts "
                      f"{seconds:6.1f} s", file=sys.stderr, flush=True)
    if args.out:
        with open(args.out, "w") as out:
            json.dump(dict(suite=args.suite, budget=args.budget, runs=runs), out, indent=1)
    print(table(args.axes.split(","), runs))

if __name__ == "__main__":
    main()
