"""Faults as scenario data (``[[faults]]``, docs/scenarios.md), on the processes engine.

The launcher (world/engines/launch.py) gives the agents of every kill or freeze fault OS processes of
their own (``process_groups``) and hands a ``FaultRunner`` to the world, which calls it before
each tick (``before_tick``) and on each tick's observation (``observation``). At a fault's
``at_s`` (the first tick with t >= at_s) the runner

* ``kill``: sends SIGKILL (or SIGTERM) to the processes of ``ids`` and waits for their
  liveliness tokens to vanish, so the tick the world records as their death is the fault's;
* ``freeze``: SIGSTOP for ``duration_s`` of simulated time, then SIGCONT. A frozen process
  sends nothing; once its Zenoh lease (``process.lease_ms``) runs out its token vanishes and
  the others go on without it; after SIGCONT its session reconnects and the world re-admits it;
* ``radio_cut``: removes every link between agents of different ``groups`` from the world's
  link sets (lockstep) for ``duration_s``;
* ``restart_world``: closes the world's Zenoh session and opens a new one (the world keeps its
  state, as if restarted from a checkpoint), then waits for every live agent to be seen again;
* ``restart_router``: closes the router and opens it again on the same endpoint; the clients
  reconnect on their own; the world waits until every live agent is back
  (``RECONNECT_TIMEOUT_S``, else a clear error: the run fails, never hangs).

``fault_results`` measures the outcome for metrics.json: the deaths (world/engines/server.py
``WorldServer.deaths``), the survivors' reconnection time, their tracking error, messages lost.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import signal
import subprocess
import time
from typing import Any

import numpy as np

from agent.core.graph import Edges
from world.sim.metrics import connectivity
from world.scenario import Fault, Scenario, flocking_params

__all__ = ["fault_ids", "process_groups", "FaultRunner", "fault_results", "RECONNECT_TIMEOUT_S", "FAULT_TAG"]

log = logging.getLogger("swarm.faults")

FAULT_TAG = 0xFA17
"""Stream tag of the draws of ``fraction`` faults (seeded with (seed, FAULT_TAG, fault index))."""
RECONNECT_TIMEOUT_S = 30.0
"""After a restart, how long the world waits for every live agent to be seen again."""
_EPS = 1e-9


def fault_ids(sc: Scenario, idx: int) -> list[int]:
    """The agents fault ``idx`` acts on: its ids, or round(fraction n) drawn from the seed."""
    f = sc.faults[idx]
    if f.fraction is None:
        return sorted(set(f.ids))
    rng = np.random.default_rng([sc.seed, FAULT_TAG, idx])
    return sorted(rng.choice(sc.swarm.n, size=round(f.fraction * sc.swarm.n), replace=False).tolist())


def process_groups(sc: Scenario, per: int) -> list[list[int]]:
    """Agent ids per OS process, ``per`` at most: the ids of each kill or freeze fault first, in
    processes of their own (a signal reaches a whole process), then the rest."""
    placed: set[int] = set()
    out: list[list[int]] = []

    def chunk(ids: list[int]) -> None:
        ids = [i for i in ids if i not in placed]
        placed.update(ids)
        out.extend(ids[a:a + per] for a in range(0, len(ids), per))

    for idx, f in enumerate(sc.faults):
        if f.kind in ("kill", "freeze"):
            chunk(fault_ids(sc, idx))
    chunk(list(range(sc.swarm.n)))
    return out


@dataclasses.dataclass(order=True)
class _Event:
    t_s: float
    order: int
    idx: int = dataclasses.field(compare=False)
    action: str = dataclasses.field(compare=False)
    """'start' or 'end' (freeze: SIGCONT; radio_cut: links back)."""


class FaultRunner:
    """Applies a scenario's faults to the processes of a launched run (see the module doc).
    ``procs``: (ids, process) per agent process; ``router``: the launcher's world.net.router.Router."""

    def __init__(self, sc: Scenario, procs: list[tuple[list[int], subprocess.Popen]], router=None) -> None:
        self.sc, self.procs, self.router = sc, procs, router
        events = []
        for idx, f in enumerate(sc.faults):
            events.append(_Event(f.at_s, 2 * idx, idx, "start"))
            if f.duration_s is not None:
                events.append(_Event(f.at_s + f.duration_s, 2 * idx + 1, idx, "end"))
        self.events = sorted(events)
        self._next = 0
        self.applied: list[dict[str, Any]] = []
        """What was done and when: {fault, kind, t_s, ids, ...} per applied fault."""
        self._frozen: dict[int, list[subprocess.Popen]] = {}
        self._cuts: dict[int, np.ndarray] = {}
        """Active radio cuts: fault index -> (n,) group label per agent."""
        self.last_fault_t_s: float | None = None
        """When the last disruption ended (a kill, a freeze's SIGCONT, a cut's end, a restart)."""

    # ------------------------------------------------------------------ hooks the world calls
    async def before_tick(self, world, tick: int, t_s: float) -> None:
        while self._next < len(self.events) and self.events[self._next].t_s <= t_s + _EPS:
            ev = self.events[self._next]
            self._next += 1
            await self._apply(world, ev, t_s)

    def observation(self, obs, t_s: float):
        """The tick's observation with the links cut by active radio cuts removed."""
        if not self._cuts:
            return obs
        keep = np.ones(len(obs.edges.i), dtype=bool)
        for label in self._cuts.values():
            keep &= label[obs.edges.i] == label[obs.edges.j]
        return dataclasses.replace(obs, edges=Edges(obs.edges.i[keep], obs.edges.j[keep]))

    def finish(self, world) -> None:
        """After the run: stop whatever is still frozen (SIGCONT, then SIGTERM: it missed the
        world's stop); name the cause of deaths nobody injected from their processes' exit status."""
        for procs in self._frozen.values():
            for pr in procs:
                _signal(pr, signal.SIGCONT)
                _signal(pr, signal.SIGTERM)
        self._frozen.clear()
        for j in world.lost:
            if j in world.death_causes:
                continue
            pr = self._proc_of(j)
            code = pr.poll() if pr is not None else None
            if code is not None and code != 0:
                how = f"signal {-code} ({signal.Signals(-code).name})" if code < 0 else f"status {code}"
                world.death_causes[j] = f"its process exited with {how}, not an injected fault"

    # ------------------------------------------------------------------ applying
    def _proc_of(self, j: int) -> subprocess.Popen | None:
        return next((pr for ids, pr in self.procs if j in ids), None)

    def _procs_for(self, ids: list[int]) -> tuple[list[subprocess.Popen], list[int]]:
        """The processes hosting ``ids`` and every id they host."""
        want = set(ids)
        hit = [(pids, pr) for pids, pr in self.procs if want & set(pids)]
        return [pr for _, pr in hit], sorted(i for pids, _ in hit for i in pids)

    async def _apply(self, world, ev: _Event, t_s: float) -> None:
        f: Fault = self.sc.faults[ev.idx]
        what = f"fault {ev.idx} ({f.kind} at t = {f.at_s:g} s)"
        rec: dict[str, Any] = {"fault": ev.idx, "kind": f.kind, "action": ev.action, "t_s": round(t_s, 9)}
        if f.kind in ("kill", "freeze"):
            procs, hosted = self._procs_for(fault_ids(self.sc, ev.idx))
            rec["ids"] = hosted
            if f.kind == "kill":
                sig = signal.SIGKILL if f.signal == "KILL" else signal.SIGTERM
                for j in hosted:
                    world.death_causes[j] = f"{what}: {sig.name}"
                log.warning("%s: %s to agents %s", what, sig.name, hosted)
                for pr in procs:
                    _signal(pr, sig)
                gone = set(hosted)
                if not await world._wait(lambda: not gone & world.alive, 10.0):
                    log.warning("%s: agents %s still look alive 10 s after the %s", what, sorted(gone & world.alive),
                                sig.name)
            elif ev.action == "start":
                for j in hosted:
                    world.death_causes[j] = f"{what}: frozen (SIGSTOP); its lease ran out"
                log.warning("%s: SIGSTOP to agents %s for %g s", what, hosted, f.duration_s)
                for pr in procs:
                    _signal(pr, signal.SIGSTOP)
                self._frozen[ev.idx] = procs
            else:
                log.warning("%s: SIGCONT to agents %s", what, hosted)
                for pr in self._frozen.pop(ev.idx, procs):
                    _signal(pr, signal.SIGCONT)
        elif f.kind == "radio_cut":
            if ev.action == "start":
                label = np.full(self.sc.swarm.n, len(f.groups), dtype=np.int64)
                for g, ids in enumerate(f.groups):
                    label[ids] = g
                self._cuts[ev.idx] = label
                log.warning("%s: radio cut between %d groups for %g s", what, len(f.groups) + 1, f.duration_s)
            else:
                self._cuts.pop(ev.idx, None)
        elif f.kind == "restart_world":
            log.warning("%s: the world's Zenoh session closes and reopens", what)
            await self._restart(world, what, self._reopen_world, went_down=False)
        elif f.kind == "restart_router":
            if self.router is None:
                raise RuntimeError(f"{what}: this run has no router of its own to restart")
            log.warning("%s: the router closes and reopens on %s", what, self.router.endpoint)
            await self._restart(world, what, self._reopen_router, went_down=True)
        if not (f.kind == "freeze" and ev.action == "start") and not (f.kind == "radio_cut" and ev.action == "start"):
            self.last_fault_t_s = t_s
        self.applied.append(rec)

    def _reopen_router(self, world) -> None:
        self.router.close()
        self.router.open()

    def _reopen_world(self, world) -> None:
        world.tr.close()
        world.alive = set()  # rebuilt from the new session's liveliness history
        world.tr.open()
        world.start()

    async def _restart(self, world, what: str, reopen, went_down: bool) -> None:
        """Reopen (router or world session) with the world's liveliness bookkeeping muted, then
        wait until every agent alive before is seen again (``went_down``: seen gone first, as a
        router restart drops every token); a clear error if some never are."""
        before = set(world.alive)
        seen: dict[int, list[bool]] = {}
        world.muted = seen

        def all_back() -> bool:
            return all(seen.get(j) and seen[j][-1] and (not went_down or False in seen[j]) for j in before)

        t0 = time.monotonic()
        try:
            reopen(world)
            back = await world._wait(all_back, RECONNECT_TIMEOUT_S)
        finally:
            world.muted = None
        world.alive = {j for j in world.alive if not seen.get(j) or seen[j][-1]}
        if not back:
            missing = sorted(before - world.alive)
            raise RuntimeError(f"{what}: agents {missing[:20]}{' ...' if len(missing) > 20 else ''} did not "
                               f"reconnect within {RECONNECT_TIMEOUT_S:g} s")
        log.warning("%s: all %d agents back after %.1f s", what, len(before), time.monotonic() - t0)


def _signal(pr: subprocess.Popen, sig: signal.Signals) -> None:
    if pr.poll() is None:
        try:
            pr.send_signal(sig)
        except ProcessLookupError:
            pass


def _fin(x: float) -> float | None:
    return round(float(x), 6) if math.isfinite(x) else None


def fault_results(res, world, runner: FaultRunner | None) -> dict[str, Any]:
    """metrics.json's ``faults`` table: what was injected, who survived, how fast the survivors'
    network was connected again (C = 1 among them), their tracking error, messages lost."""
    sc = res.scenario
    deaths = world.deaths()
    dead = {d["id"] for d in deaths if "readmitted_t_s" not in d}
    survivors = np.array([i for i in range(sc.swarm.n) if i not in dead], dtype=np.int64)
    times = [d["t_s"] for d in deaths]
    if runner is not None and runner.last_fault_t_s is not None:
        times.append(runner.last_fault_t_s)
    t_ref = max(times) if times else None
    out: dict[str, Any] = {"injected": runner.applied if runner is not None else [], "survivors": len(survivors),
                           "after_t_s": t_ref}
    r = flocking_params(sc).r_m
    ts = np.asarray(res.t_s)
    after = [k for k, t in enumerate(ts) if t_ref is not None and t >= t_ref - _EPS]
    conn = [connectivity(res.positions[k][survivors], r) for k in after] if len(survivors) else []
    first = next((i for i, c in enumerate(conn) if c >= 1.0 - 1e-12), None)
    out["reconnect_s"] = _fin(ts[after[first]] - t_ref) if first is not None else None
    out["survivors_connected_final"] = bool(conn and conn[-1] >= 1.0 - 1e-12)
    out["survivors_connectivity_min"] = _fin(min(conn)) if conn else None
    errs = []
    for k in after:
        tgt = next((x for x in res.targets[k] if x is not None), None)
        if tgt is not None and len(survivors):
            errs.append(float(np.linalg.norm(res.positions[k][survivors].mean(axis=0) - np.asarray(tgt))))
    out["survivors_com_error_mean"] = _fin(float(np.mean(errs))) if errs else None
    out["survivors_com_error_final"] = _fin(errs[-1]) if errs else None
    dead_drops = sum(st.dead_drops for st in world.stats.values())
    deadline = sum(st.deadline_drops for st in world.stats.values()) + world.cmd_missing
    out["messages_lost"] = {"deadline": deadline, "dead_sender": dead_drops, "total": deadline + dead_drops}
    return out
