"""Tune the flight suite's pitch loop twice on the same objective: with
quadtune's own search and with pycma, then plot both. Run it as a script
(python examples/python/tune_with_cma.py) or cell by cell in a notebook
(each `# %%` starts a cell). Needs `pip install ./crates/python cma matplotlib`.

The objective is quadtune.Objective: the function `quadtune optimize`
minimises on one loop (spec 4b's step cost and 4c's gust cost over the 8
draws of the +/-5 % neighbourhood, plus the penalties of Ms <= 2, held on
the draws and on each vehicle with one parameter at an end of its range, and
of 10 % overshoot),
over the tuner's own box: coordinates in [0, 1], the gains
log-uniform within two decades of Table 2's. Both searches get the same
number of rollouts: quadtune's share for one loop of `optimize --axis all`.
"""

# %% The objective
import copy
import sys
import time

import cma
import matplotlib

if "ipykernel" not in sys.modules:
    matplotlib.use("Agg")  # a script writes the picture; a notebook shows it
import matplotlib.pyplot as plt
import numpy as np

import quadtune

SUITE, AXIS, SEED = "flight", "pitch", 1
f = quadtune.Objective(SUITE, AXIS)
budget = f.budget // 4  # one loop's share of optimize --axis all: 18,000 rollouts
calls = budget // f.rollouts_per_call
print(f)
print(f"budget {budget} rollouts = {calls} calls of {f.rollouts_per_call} rollouts")
print(f"Table 2's gains: {f(f.x0):.3f} (cost plus penalty; they break Ms <= 2)")

# %% quadtune's own search (the default method, cmaes+nm)
start = time.perf_counter()
file = quadtune.optimize(SUITE, axis=AXIS, seed=SEED, budget=budget)
quadtune_s = time.perf_counter() - start
quadtune_best = f(f.coordinates(file["axes"][AXIS]))  # on the objective pycma gets
print(f"quadtune: {quadtune_best:.3f} in {quadtune_s:.1f} s, gains {file['axes'][AXIS]}")

# %% pycma on the same objective, the same rollouts, every generation one batch
start = time.perf_counter()
es = cma.CMAEvolutionStrategy(
    f.x0, 0.25, {"bounds": list(f.bounds), "seed": SEED, "maxfevals": calls, "verbose": -9}
)
history = []  # (rollouts, best so far)
# Whole generations only, within the budget (pycma checks maxfevals after one).
while not es.stop() and es.countevals + es.popsize <= calls:
    X = np.clip(es.ask(), 0.0, 1.0)
    values = f.batch(X)
    es.tell(X, values.tolist())
    best = min(values.min(), history[-1][1] if history else np.inf)
    history.append((es.countevals * f.rollouts_per_call, best))
cma_s = time.perf_counter() - start
x_cma = np.clip(es.result.xbest, 0.0, 1.0)
cma_best = f(x_cma)
print(f"pycma:    {cma_best:.3f} in {cma_s:.1f} s, gains {f.gains(x_cma)}")

# %% Both, flown: the pitch step and the pitch gust with each loop's gains
pycma_file = copy.deepcopy(file)
pycma_file["axes"][AXIS] = {**file["axes"][AXIS], **f.gains(x_cma)}
runs = {
    "Table 2": None,
    f"quadtune ({quadtune_best:.2f})": file,
    f"pycma ({cma_best:.2f})": pycma_file,
}
fig, (conv, step, gust) = plt.subplots(1, 3, figsize=(15, 4.5))
for stage in file["convergence"][AXIS]:
    r, v = zip(*stage["best"])
    # The joint pass scores the mean plus the worst over 22 draws: its own scale.
    joint = " (mean + worst)" if stage["stage"].startswith("joint") else ""
    conv.step(r, v, where="post", label=f"quadtune: {stage['stage']}{joint}")
r, v = zip(*history)
conv.step(r, v, where="post", label="pycma, every draw")
conv.axhline(quadtune_best, color="k", lw=0.8, ls=":", label="quadtune's result")
conv.set(xlabel="rollouts", ylabel="best objective", yscale="log", title="search")
conv.legend(fontsize=7)
for name, gains in runs.items():
    for ax, case in ((step, f"{AXIS}-step"), (gust, f"{AXIS}-gust")):
        (c,) = quadtune.simulate(SUITE, gains=gains, case=case)["cases"]
        tr = c["trajectory"]
        ax.plot(tr["t"], np.degrees(tr[AXIS]), label=name)
        if ax is step:
            reference = tr
step.plot(reference["t"], np.degrees(reference[f"ref_{AXIS}"]), "k:", lw=0.8, label="reference")
step.set(xlabel="t [s]", ylabel=f"{AXIS} [deg]", title=f"{AXIS} step (nominal vehicle)")
gust.set(xlabel="t [s]", ylabel=f"{AXIS} [deg]", title=f"{AXIS} gust (nominal vehicle)")
step.legend(fontsize=8)
fig.tight_layout()
fig.savefig("tune_with_cma.png", dpi=110)
print("wrote tune_with_cma.png")
