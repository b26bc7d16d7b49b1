"""`swarm bench` part: the batch engine against the plain vectorised reference (bench/reference.py).

For N = 120, 1,000 and 10,000 and the laws No-CoM and Multi-CoM (ch2_sine: two obstacles, the
target known to all; the box grows with N at the 120-agent density), the engine (``run_batch``,
everything a run does: sensing, the tick plan, target relaying, the law, integration) and the
reference (cKDTree pairs, numpy per-pair terms, bincount) run the same steps from the same state,
interleaved ``reps`` times; each figure is the best of its repetitions (the least disturbed by
the machine's other load), the ratio engine / reference of those. Also: the one-off cost of a
fresh process's first batch run (numba loading the cached kernels).
"""

from __future__ import annotations

import subprocess
import sys
import time

import numpy as np

from bench.suite import Log, Row
from world.scenario import load_scenario
from bench.reference import Reference
from world.engines.batch import run_batch
from world.sim.physics import initial_state

ORDER = 10
LAWS = {"no_com": "No-CoM", "multi_com": "Multi-CoM"}


def scenario(n: int, steps: int, law: str):

    side = max(30.0, 8.2 * n**0.5)  # ~ the 120-agent [0, 90]^2 density
    return load_scenario("ch2_sine", [f"swarm.n={n}", f"swarm.box_max_m=[{side:.1f}, {side:.1f}]",
                                      f"sim.steps={steps}", f"control.law={law!r}", "sim.record_every=1000000"])


def measure(n: int, steps: int, law: str, reps: int) -> dict:
    """Best-of-``reps`` wall and CPU seconds of the engine and the reference over ``steps`` ticks."""

    sc = scenario(n, steps, law)
    ref = Reference(sc)
    run_batch(scenario(n, 2, law), record_steps=False)  # warm: kernels loaded, caches filled
    engine, reference = [], []
    for _ in range(reps):
        w, c = time.perf_counter(), time.process_time()
        res = run_batch(sc, record_steps=False)
        engine.append((time.perf_counter() - w, time.process_time() - c))
        q, p = initial_state(sc)
        w, c = time.perf_counter(), time.process_time()
        q, p = ref.run(q, p, steps)
        reference.append((time.perf_counter() - w, time.process_time() - c))
    e_wall, e_cpu = min(t[0] for t in engine), min(t[1] for t in engine)
    r_wall, r_cpu = min(t[0] for t in reference), min(t[1] for t in reference)
    return {"n": n, "steps": steps, "law": law, "reps": reps, "engine_wall_s": e_wall, "engine_cpu_s": e_cpu,
            "reference_wall_s": r_wall, "reference_cpu_s": r_cpu, "ratio_cpu": r_cpu / e_cpu,
            "max_position_difference_m": float(np.abs(res.final_q - q).max())}


def first_run_s() -> float:
    """CPU seconds a fresh process spends on its first (2-step, N = 20) batch run, imports included:
    numba's start-up and loading the cached kernels (the first run after installing also compiles)."""
    code = ("import time; from bench.batch import scenario; "
            "from world.engines.batch import run_batch; run_batch(scenario(20, 2, 'multi_com'), record_steps=False); "
            "print(time.process_time())")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)  # fills the cache if empty
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1])


def rows(quick: bool, log: Log) -> list[Row]:
    steps = {120: 300, 1000: 40, 10000: 6} if quick else {120: 2000, 1000: 300, 10000: 40}
    reps = 3 if quick else 5
    out: list[Row] = []
    for n, st in steps.items():
        for law, label in LAWS.items():
            m = measure(n, st, law, reps)
            engine = n * st / m["engine_wall_s"]
            reference = n * st / m["reference_wall_s"]
            log(f"  N={n} {label}: engine {engine:,.0f} agent-steps/s, reference {reference:,.0f} "
                f"(ratio {engine / reference:.2f}, by CPU time {m['ratio_cpu']:.2f})")
            out.append(Row(f"batch/{law}/n={n}", f"batch, agent-steps/s, N = {n:,} ({label}, obstacles)", engine,
                           "agent-steps/s", reference=reference, reference_name="numpy + cKDTree reference",
                           goal=">= 1.0", n=n, series=f"batch {label}", ticks_per_s=st / m["engine_wall_s"],
                           extra=m))
            out.append(Row(f"reference/{law}/n={n}", f"reference, agent-steps/s, N = {n:,} ({label})", reference,
                           "agent-steps/s", n=n, series=f"reference {label}", ticks_per_s=st / m["reference_wall_s"]))
    big = next(r for r in out if r.key == "batch/multi_com/n=10000")
    out.append(Row("batch/multi_com/n=10000/absolute", "batch, agent-steps/s, N = 10,000 (Multi-CoM), absolute",
                   big.value, "agent-steps/s", goal=">= 1000000"))
    cpu = big.extra["n"] * big.extra["steps"] / big.extra["engine_cpu_s"]
    out.append(Row("batch/multi_com/n=10000/per_cpu_s", "batch, agent-steps per CPU second, N = 10,000 (Multi-CoM)",
                   cpu, "agent-steps/CPU s", goal=">= 1000000"))
    first = first_run_s()
    log(f"  first batch run of a fresh process (kernels from numba's cache): {first:.2f} CPU s")
    out.append(Row("batch/first_run_cpu_s", "batch, first run of a fresh process (imports, numba start-up, cached "
                   "kernels)", first, "CPU s"))
    return out
