"""`swarm-world`: the simulator as a Zenoh process (lockstep or realtime).

Lockstep tick k: publish every live agent's ``obs`` (own state, the radio's link set, the
target if sensed, obstacles in range), wait for every live agent's ``cmd`` of tick k
(recovering a missing one from the agent's history queryable, dropping a dead agent),
integrate (2.18), publish ``world/truth``. Realtime: the same at a fixed wall-clock rate
with the latest command per agent (zero-order hold, zero when stale).
"""

from __future__ import annotations

import asyncio
import logging
import sys
import time
from typing import Any, Awaitable, Callable

import numpy as np

from agent import protocol as proto
from agent.runtime.transport import Transport, Wake, make_config
from world.sim.record import RunResult, make_recorder, record
from world.sim.physics import target_paths
from world.sim.sensors import Sensors, target_truth
from world.sim.physics import initial_state, integrate, obstacle_arrays
from world.scenario import Scenario
from world.words import seconds
from agent.runtime.connect import connected
from agent.config import config_fields, config_hash
from world.to_agent import agent_config
from world.engines.faults import fault_results

__all__ = ["WorldServer", "serve", "serve_world", "HandshakeError", "StartupError"]

log = logging.getLogger("swarm.world")

Progress = Callable[[int, int], None]


def _seen_rows(sensed, n: int) -> list[list[proto.TargetSeen]]:
    """Every agent's row of a sensed table (targets or predators) as obs entries, in one pass."""
    rows: list[list[proto.TargetSeen]] = [[] for _ in range(n)]
    hit_i, hit_m = np.nonzero(sensed.mask)  # row-major: each agent's targets in increasing index
    if len(hit_i):
        pos, vel = sensed.pos_m[hit_i, hit_m].tolist(), sensed.vel_mps[hit_i, hit_m].tolist()
        for i, m, x, v in zip(hit_i.tolist(), hit_m.tolist(), pos, vel):
            rows[i].append(proto.TargetSeen(m, x, v))
    return rows


def _cell_rows(cells, n: int) -> list[list[proto.CellMeasurement]]:
    """Every agent's cell measurements (Chapter 6) as obs entries ([] when none this tick)."""
    rows: list[list[proto.CellMeasurement]] = [[] for _ in range(n)]
    if cells is not None:
        for i, k, v, w in zip(cells.row.tolist(), cells.cell.tolist(), cells.value.tolist(), cells.var.tolist()):
            rows[i].append(proto.CellMeasurement(k, v, w))
    return rows


class StartupError(RuntimeError):
    """Some agents never came up."""


class HandshakeError(StartupError):
    """Some agents run another agent config or protocol version than the world."""


class WorldServer:
    def __init__(self, tr: Transport, sc: Scenario, run: str, progress: Progress | None = None,
                 clock: Callable[[], float] = time.monotonic, observers: list | None = None) -> None:
        self.observers = list(observers or [])
        self.tr, self.sc, self.run_id, self.progress, self.clock = tr, sc, run, progress, clock
        self.n = sc.swarm.n
        self.alive: set[int] = set()
        self.drops = proto.DropCounter()
        self.stats: dict[int, proto.Stats] = {}
        self.cmd_recovered = 0
        self.cmd_missing = 0
        self._stats_seen: dict[int, int] = {}
        """Stats messages received per agent (one per handshake, one at the stop)."""
        self.reports: dict[int, dict[int, dict[str, float]]] = {}
        """Episode -> agent id -> that agent's law report of the episode (``Stats.law``)."""
        self._cmds: dict[int, dict[int, proto.Cmd]] = {}
        self._latest_cmd: dict[int, proto.Cmd] = {}
        self._wake = Wake()
        self._known = range(self.n)
        self._obs_keys = [proto.obs_key(run, i) for i in range(self.n)]
        """Every agent's obs key, built (and checked) once, not once per agent per tick."""
        self._law: dict[int, dict[str, float]] = {}
        """Observers only: each agent's newest law report (``Belief.extra``)."""
        self.lost: dict[int, int] = {}
        """Agents whose liveliness vanished during a run (and stayed gone ``loss_confirm_s``) -> the
        tick the world was at when it vanished."""
        self.loss_confirm_s = sc.process.loss_confirm_s
        """How long a vanished liveliness token must stay gone before the agent is reported lost
        (not waited for when ``death_causes`` names an injected fault for it)."""
        self._suspects: dict[int, tuple[int, float]] = {}
        """Agents whose token vanished, not yet confirmed lost -> (tick, clock) when it vanished."""
        self.blips: dict[int, int] = {}
        """Agents whose token vanished and came back within ``loss_confirm_s`` -> how many times
        (a session that dropped and reconnected, or a liveliness glitch; never reported as lost)."""
        self._tick: int | None = None
        self.readmitted: dict[int, int] = {}
        """Lost agents whose liveliness came back (a frozen process resumed) -> the tick."""
        self.death_causes: dict[int, str] = {}
        """Why an agent is expected to vanish (an injected fault, world/engines/faults.py) -> the cause."""
        self.hooks = None
        """world/engines/faults.py FaultRunner: faults applied tick by tick (None: no faults)."""
        self._strangers: set[int] = set()
        self.muted: dict[int, list[bool]] | None = None
        """While a fault restarts the router or the world's session: each agent's liveliness changes
        (True: up), which then update ``alive`` only (nobody is recorded as lost)."""

        self.config_hash = config_hash(agent_config(sc))
        self.config_fields = config_fields(agent_config(sc))
        """The agents' config key by key: sent at handshakes so a mismatch names the keys."""
        """What every node must run: checked at each handshake (``HandshakeError``)."""

    # ------------------------------------------------------------------ inbound
    def _on_alive(self, key: str, alive: bool) -> None:
        j = proto.alive_id(key)
        if j is not None and j in self._known:
            if self.muted is not None:
                self.muted.setdefault(j, []).append(alive)
            elif not alive and j in self.alive and self._tick is not None:
                # Not lost yet: the others go on without it at once, but it is reported lost only
                # if its token stays gone for loss_confirm_s (``_confirm``).
                self._suspects[j] = (self._tick, self.clock())
                if j in self.death_causes:  # an injected fault (kill, freeze): a known loss, no doubt to wait out
                    self._confirm(j)
                else:
                    asyncio.get_running_loop().call_later(self.loss_confirm_s, self._confirm, j, self._suspects[j])
            elif alive and j in self._suspects:
                tick, since = self._suspects.pop(j)
                self.blips[j] = self.blips.get(j, 0) + 1
                log.warning("agent %d: its liveliness token vanished at tick %d and came back %.2f s later, within "
                            "process.loss_confirm_s = %g s: not lost (a dropped and reconnected session, or a slow "
                            "machine)", j, tick, self.clock() - since, self.loss_confirm_s)
            elif alive and j in self.lost and j not in self.alive and self._tick is not None:
                self.readmitted[j] = self._tick
                log.warning("agent %d is back at tick %d (lost at tick %d): re-admitted", j, self._tick, self.lost[j])
            (self.alive.add if alive else self.alive.discard)(j)
            self._wake.set()
        elif j is not None and alive and j not in self._strangers:
            self._strangers.add(j)
            log.warning("an agent with id %d joined run %r, but this world's swarm has n = %d (ids 0..%d): it runs "
                        "another scenario or swarm.n; it is ignored", j, self.run_id, self.n, self.n - 1)

    def _confirm(self, j: int, suspect: tuple[int, float] | None = None) -> None:
        """Agent j's token has stayed gone ``loss_confirm_s``: report it lost at the tick it vanished
        (``suspect``: only if it is still that same disappearance)."""
        if j not in self._suspects or (suspect is not None and self._suspects[j] != suspect):
            return
        tick, _ = self._suspects.pop(j)
        self.lost.setdefault(j, tick)
        self.readmitted.pop(j, None)
        why = self.death_causes.get(j, "its liveliness token is gone: crashed, killed, or its link is down "
                                       "for longer than its lease")
        log.warning("agent %d lost at tick %d, t = %.3f s (%s); the others go on without it", j, tick,
                    tick * self.sc.sim.dt_s, why)
        self._wake.set()

    def confirm_losses(self) -> None:
        """Report every agent whose token is gone and not back yet as lost now (the end of a run)."""
        for j in list(self._suspects):
            self._confirm(j)

    def _on_cmd(self, key: str, payload: bytes) -> None:
        msg = proto.decode("cmd", payload, self.drops, known_ids=self._known, dim=self.sc.sim.dim,
                           max_tick=None if self._tick is None else self._tick + 1, key_id=proto.agent_key_id(key))
        if msg is None:
            return
        self._cmds.setdefault(msg.tick, {})[msg.id] = msg
        prev = self._latest_cmd.get(msg.id)
        if prev is None or prev.tick <= msg.tick:
            self._latest_cmd[msg.id] = msg
        self._wake.set()

    def _on_stats(self, key: str, payload: bytes) -> None:
        msg = proto.decode_stats(payload, self.drops, known_ids=self._known, key_id=proto.agent_key_id(key))
        if msg is None:
            return
        self.stats[msg.id] = msg
        self._stats_seen[msg.id] = self._stats_seen.get(msg.id, 0) + 1
        if msg.episode >= 0 and msg.law:
            self.reports.setdefault(msg.episode, {})[msg.id] = dict(msg.law)
        self._wake.set()

    def _on_belief(self, key: str, payload: bytes) -> None:
        msg = proto.decode("belief", payload, self.drops, known_ids=self._known, dim=self.sc.sim.dim,
                           key_id=proto.agent_key_id(key))
        if msg is not None:
            self._law[msg.id] = dict(msg.extra)

    def _law_reports(self) -> list[dict[str, float]] | None:
        return [self._law.get(i, {}) for i in range(self.n)] if self._law else None

    def start(self) -> None:
        if self.observers:  # the dashboard draws what the agents report of their law (their beliefs)
            self.tr.subscribe(proto.belief_sub(self.run_id), self._on_belief)
        self.tr.watch_alive(proto.alive_sub(self.run_id), self._on_alive)
        self.tr.subscribe(proto.cmd_sub(self.run_id), self._on_cmd)
        # every agent's cmd key, declared: each of the N cmds a tick is then routed from a cache
        self.tr.declare_keys(proto.cmd_key(self.run_id, i) for i in range(self.n))
        self.tr.subscribe(proto.stats_sub(self.run_id), self._on_stats)

    async def _wait(self, cond: Callable[[], bool], timeout_s: float) -> bool:
        return await self._wake.until(cond, timeout_s, clock=self.clock)

    async def wait_for_agents(self, timeout_s: float, check: Callable[[], None] | None = None,
                              up: Progress | None = None) -> None:
        """Wait until all n liveliness tokens are up; ``check`` may raise (a process died);
        ``up(k, n)`` is told each new count of agents up (start-up progress)."""
        deadline = self.clock() + timeout_s
        told = -1
        while True:
            if up is not None and len(self.alive) != told:
                told = len(self.alive)
                up(min(told, self.n), self.n)
            if len(self.alive) >= self.n:
                return
            if check is not None:
                check()
            if self.clock() > deadline:
                missing = sorted(set(self._known) - self.alive)
                raise StartupError(f"{len(missing)} of {self.n} agents did not come up within {seconds(timeout_s)}: "
                                   f"{missing[:20]}{' ...' if len(missing) > 20 else ''}")
            seen = len(self.alive)
            await self._wait(lambda: len(self.alive) >= self.n or (up is not None and len(self.alive) != seen), 0.5)

    async def _collect_cmds(self, tick: int, ids: list[int]) -> dict[int, proto.Cmd]:
        s = self.sc.process
        start = self.clock()
        asked: set[int] = set()
        ids_set, memo = set(ids), [-1, 0]

        def complete() -> bool:
            # Checked at every wake-up (up to one per cmd): O(1) until the count says it may be
            # done; the full O(N) check made it O(N^2) per tick.
            if len(self.alive) != memo[0]:
                memo[0], memo[1] = len(self.alive), len(ids_set & self.alive)
            box = self._cmds.get(tick, {})
            return len(box) >= memo[1] and all(i in box or i not in self.alive for i in ids)

        while True:
            box = self._cmds.get(tick, {})
            missing = [i for i in ids if i not in box and i in self.alive]
            if not missing:
                return box
            elapsed = self.clock() - start
            if elapsed >= s.round_deadline_s:
                self.cmd_missing += len(missing)
                log.warning("tick %d: no cmd from %s by the deadline; they get u = 0", tick, missing)
                return box
            if elapsed >= s.recovery_after_s and tick >= 0:  # a handshake ack (tick < 0) has no history
                for i in missing:
                    if i not in asked and i in self.alive:  # one that vanished meanwhile has nothing to give
                        asked.add(i)
                        for _, payload in await self.tr.get(proto.hist_key(self.run_id, i, "cmd", tick), timeout_s=1.0):
                            msg = proto.decode("cmd", payload, self.drops, known_ids=self._known)
                            if msg is not None and msg.tick == tick and msg.id == i and i not in box:
                                self.cmd_recovered += 1
                                self._cmds.setdefault(tick, {})[i] = msg
            await self._wait(complete, 0.05 if elapsed >= s.recovery_after_s else s.recovery_after_s - elapsed)

    def _publish_obs(self, tick: int, t_s: float, obs, centers: np.ndarray, radii: np.ndarray,
                     live: list[int], episode: int = 0, handshake: bool = False) -> None:
        """Every live agent's ``Obs`` of this tick. The per-agent parts (links, targets, obstacles,
        predators, cells) are cut from whole-swarm arrays in one pass each, not agent by agent."""
        n, edges = self.n, obs.edges
        bounds = np.searchsorted(edges.i, np.arange(n + 1)).tolist()
        nbrs = edges.j.tolist()
        live_set = None if len(live) == n else set(live)
        q, p = obs.q.tolist(), obs.p.tolist()
        targets = _seen_rows(obs.sensed, n)
        predators = _seen_rows(obs.predators, n) if obs.predators is not None else None
        cells = _cell_rows(obs.cells, n) if obs.cells is not None else None
        seen: list[list[proto.ObstacleSeen]] = [[] for _ in range(n)]
        if len(radii):  # obstacles whose boundary is within sensing range of each agent
            clear = np.linalg.norm(obs.q[:, None, :] - centers[None, :, :], axis=2) - radii
            rings = [proto.ObstacleSeen(c, r) for c, r in zip(centers.tolist(), radii.tolist())]
            for i, k in zip(*(a.tolist() for a in np.nonzero(clear <= self.sc.sensing.obstacle_range_m))):
                seen[i].append(rings[k])
        extra = {'config_hash': self.config_hash, 'protocol': proto.PROTOCOL_VERSION,
                 'config': self.config_fields} if handshake else {}
        put, keys, encode, Obs = self.tr.put, self._obs_keys, proto.encode, proto.Obs
        for i in live:
            links = nbrs[bounds[i]:bounds[i + 1]]
            if live_set is not None:
                links = [j for j in links if j in live_set]
            msg = Obs(tick, i, t_s, q[i], p[i], links, targets[i], seen[i], predators[i] if predators is not None else [],
                      episode, handshake, cells=cells[i] if cells is not None else [], **extra)
            put(keys[i], encode(msg))

    def _publish_truth(self, tick: int, t_s: float, q: np.ndarray, p: np.ndarray, paths, predators=None) -> None:
        """``predators``: ``Sensors.predator_truth()`` (None: the scenario has none)."""
        truth = target_truth(paths, t_s)
        targets = [np.concatenate(tr).tolist() if tr is not None else [] for tr in truth]
        predators = [np.concatenate(pr).tolist() if pr is not None else [] for pr in predators or []]
        self.tr.put(proto.truth_key(self.run_id), proto.encode(
            proto.Truth(tick, t_s, list(range(self.n)), q.tolist(), p.tolist(), targets, predators)))

    async def run(self, sc: Scenario | None = None, episode: int = 0, tick0: int = 0) -> RunResult:
        """One run of ``sc`` (default: the server's scenario); learning episodes call it once per
        episode with that episode's scenario (world/runs/learn.py), ticks numbered from ``tick0``."""
        sc = sc or self.sc
        start = time.perf_counter()
        paths = target_paths(sc)
        centers, radii = obstacle_arrays(sc)
        q, p = initial_state(sc)
        n, dim = q.shape
        dt, steps = sc.sim.dt_s, sc.sim.steps
        sensors = Sensors(sc, paths, episode=episode)
        groups = np.zeros(n, dtype=np.int64)
        res = RunResult(scenario=sc, engine="processes", wall_s=0.0, recorder=make_recorder(sc),
                        observers=self.observers)
        period = 1.0 / sc.sim.realtime_hz
        # Handshake tick tick0 - 1: every agent subscribes to the cells around its start position,
        # reports its stats (with the episode just ended) and acks; Zenoh keeps a session's
        # declarations and puts in order, so after the acks the router knows every subscription
        # and the first tick loses nothing.
        live = sorted(self.alive)
        self._publish_obs(tick0 - 1, 0.0, Sensors(sc, paths, episode=episode).observe(q, p, 0.0), centers, radii,
                          live, episode, handshake=True)
        await self._collect_cmds(tick0 - 1, live)
        self._cmds.pop(tick0 - 1, None)
        self.check_handshake(live)
        if episode > 0:
            await self._wait(lambda: all(i in self.reports.get(episode - 1, {}) or i not in self.alive for i in live),
                             self.sc.process.round_deadline_s)
        next_tick = self.clock()
        for k in range(steps):
            t = k * dt
            if k % sc.sim.record_every == 0:
                pred = sensors.predator_truth() if sc.predators else None
                record(res, k, t, q, p, paths, groups=groups.copy(), predators=pred, law=self._law_reports)
                self._publish_truth(k, t, q, p, paths, pred)
            self._tick = tick0 + k
            if self.hooks is not None:
                await self.hooks.before_tick(self, tick0 + k, t)
            live = sorted(self.alive)
            if not live:
                raise RuntimeError(f"every agent is gone at tick {tick0 + k} (t = {t:.3f} s): "
                                   f"{self.death_summary() or 'none is alive'}")
            obs = sensors.observe(q, p, t)
            if self.hooks is not None:
                obs = self.hooks.observation(obs, t)
            self._publish_obs(tick0 + k, t, obs, centers, radii, live, episode)
            u = np.zeros((n, dim))
            if sc.sim.clock == "lockstep":
                cmds = await self._collect_cmds(tick0 + k, live)
                for i, c in cmds.items():
                    u[i] = c.accel_mps2
                    groups[i] = c.group
                self._cmds.pop(tick0 + k, None)
            else:
                next_tick += period
                await asyncio.sleep(max(0.0, next_tick - self.clock()))
                for i, c in self._latest_cmd.items():
                    if c.tick >= tick0 + k - 5:
                        u[i] = c.accel_mps2
                        groups[i] = c.group
            q, p = integrate(q, p, u, dt)
            if self.progress is not None:
                self.progress(k + 1, steps)
        pred = sensors.predator_truth() if sc.predators else None
        record(res, steps, steps * dt, q, p, paths, groups=groups.copy(), predators=pred, law=self._law_reports)
        self._publish_truth(steps, steps * dt, q, p, paths, pred)
        res.final_q, res.final_p = q, p
        res.wall_s = time.perf_counter() - start
        res.extra["ticks_per_s"] = round(steps / res.wall_s, 2)
        res.extra["informed"] = np.flatnonzero(sensors.informed_agents()).tolist()
        return res

    def check_handshake(self, ids: list[int]) -> None:
        """Raise HandshakeError if a node among ``ids`` runs another config or protocol version."""
        bad = {}
        for i in ids:
            st = self.stats.get(i)
            if st is None:
                continue  # no stats by the deadline: it is counted as missing, not as a mismatch
            why = st.error or proto.handshake_mismatch(self.config_hash, proto.PROTOCOL_VERSION,
                                                       st.config_hash, st.protocol)
            if why:
                bad[i] = proto.handshake_mismatch(st.config_hash, st.protocol, self.config_hash,
                                                  proto.PROTOCOL_VERSION, st.config, self.config_fields,
                                                  f"at agent {i}") or why
        if bad:
            ids_bad = sorted(bad)
            raise HandshakeError(f"agents {ids_bad[:20]}{' ...' if len(ids_bad) > 20 else ''} do not run what this "
                                 f"world runs: {bad[ids_bad[0]]}")

    async def stop_agents(self, timeout_s: float = 10.0) -> None:
        """Broadcast stop and wait for every agent's final stats (or the timeout)."""
        seen = dict(self._stats_seen)  # the handshakes' stats came before: wait for the final ones
        self.tr.put(proto.ctl_key(self.run_id), proto.encode(proto.Control("stop", -1)))
        expected = set(self.alive)
        # Every agent alive at the stop either reports or disappears (a crash); counting only
        # len(stats) >= len(alive) would stop early when a faster process has already exited.
        await self._wait(lambda: all(self._stats_seen.get(j, 0) > seen.get(j, 0) or j not in self.alive
                                     for j in expected), timeout_s)

    def deaths(self) -> list[dict[str, object]]:
        """Every agent lost during the run: {id, t_s, cause} (and readmitted_t_s if it came back)."""
        dt = self.sc.sim.dt_s
        out = []
        for j, tick in sorted(self.lost.items(), key=lambda kv: (kv[1], kv[0])):
            d: dict[str, object] = {"id": j, "t_s": round(tick * dt, 9),
                                    "cause": self.death_causes.get(j, "liveliness lost (not an injected fault)")}
            if j in self.readmitted:
                d["readmitted_t_s"] = round(self.readmitted[j] * dt, 9)
            out.append(d)
        return out

    def death_summary(self) -> str:
        """One line on who died during the run ("" if nobody did)."""
        if not self.lost:
            return ""
        gone = [d for d in self.deaths() if "readmitted_t_s" not in d]
        back = len(self.lost) - len(gone)
        head = ", ".join(f"agent {d['id']} at t = {d['t_s']:.3f} s" for d in gone[:10])
        return (f"{len(gone)} of {self.n} agents died during the run" + (f": {head}" if head else "")
                + (" ..." if len(gone) > 10 else "") + (f"; {back} lost and re-admitted" if back else ""))

    def message_counts(self) -> dict[str, object]:
        sent: dict[str, int] = {}
        received: dict[str, int] = {}
        dropped: dict[str, int] = {f"{c}:{r}": v for c, per in self.drops.by_reason.items() for r, v in per.items()}
        for st in self.stats.values():
            for c, v in st.sent.items():
                sent[c] = sent.get(c, 0) + v
            for c, v in st.received.items():
                received[c] = received.get(c, 0) + v
            for c, v in st.dropped.items():
                dropped[c] = dropped.get(c, 0) + v
        return {
            "messages": {"sent": sent, "received": received},
            "dropped": dropped,
            "recovered": sum(st.recovered for st in self.stats.values()) + self.cmd_recovered,
            "deadline_drops": sum(st.deadline_drops for st in self.stats.values()) + self.cmd_missing,
            "stats_from_agents": len(self.stats),
            "law_final": {j: dict(st.law) for j, st in sorted(self.stats.items()) if st.law},
            **({"lost_agents": {str(j): t for j, t in sorted(self.lost.items())}} if self.lost else {}),
            **({"liveliness_blips": {str(j): c for j, c in sorted(self.blips.items())}} if self.blips else {}),
            "deaths": self.deaths(),
            **self._partition_counts(),
        }

    def _partition_counts(self) -> dict[str, object]:
        parts = {j: st.partition for j, st in self.stats.items() if st.partition}
        if not parts:
            return {}
        return {"partition": {
            "method": self.sc.partition.method,
            "events": max(p.get("events", 0) for p in parts.values()),
            "rounds": max(p.get("rounds", 0) for p in parts.values()),
            "messages": sum(p.get("messages", 0) for p in parts.values()),
            "seed": next((j for j, p in sorted(parts.items()) if p.get("seed")), None),
            "seeds": sorted(j for j, p in parts.items() if p.get("seed")),
            "rejected": sum(p.get("rejected", 0) for p in parts.values()),
            "selected": sorted(j for j, p in parts.items() if p.get("joined")),
        }}


async def serve_world(connect: list[str], sc: Scenario, run: str, progress: Progress | None = None,
                      startup_timeout_s: float | None = None, check: Callable[[], None] | None = None,
                      observers: list | None = None, config=None, connect_timeout_s: float = 0.0) -> RunResult:
    async def one_run(world: WorldServer) -> RunResult:
        return await world.run()

    return await serve(connect, sc, run, one_run, progress, startup_timeout_s, check, observers, config,
                       connect_timeout_s=connect_timeout_s)


def _add_counts(res: RunResult, world: WorldServer, hooks) -> None:
    """The run's message counts and deaths (and the faults table) into ``res.extra``."""
    res.extra.update(world.message_counts())
    if hooks is not None or world.lost:

        res.extra["faults"] = fault_results(res, world, hooks)


async def serve(connect: list[str], sc: Scenario, run: str, body: Callable[[WorldServer], Awaitable[Any]],
                progress: Progress | None = None, startup_timeout_s: float | None = None,
                check: Callable[[], None] | None = None, observers: list | None = None, config=None,
                hooks=None, connect_timeout_s: float = 0.0, startup: Progress | None = None) -> Any:
    """Open a session, wait for the agents, run ``body(world)``, stop the agents; a RunResult
    returned by the body gets the run's message counts in ``extra``. ``config``: a prepared Zenoh
    config (TLS, lease); default: a plain client of ``connect``. ``hooks``: a FaultRunner
    (world/engines/faults.py). ``connect_timeout_s``: retry reaching the router this long (agent/runtime/connect.py).
    ``startup(k, n)``: k of n agents up."""

    async with connected(config if config is not None else make_config("client", connect), connect,
                         connect_timeout_s, lambda m: print(m, file=sys.stderr, flush=True), "swarm-world") as tr:
        world = WorldServer(tr, sc, run, progress, observers=observers)
        world.hooks = hooks
        world.start()
        res = failed = None
        try:
            await world.wait_for_agents(startup_timeout_s or sc.process.startup_timeout_s, check, startup)
            res = await body(world)
        except BaseException as exc:
            failed = exc
            raise
        finally:
            world.confirm_losses()
            if hooks is not None:
                hooks.finish(world)
            if summary := world.death_summary():
                log.warning("%s", summary)
            # An interrupted run (a signal, a failed start) does not wait long for the agents'
            # goodbyes: the launcher reaps them, and Ctrl-C must end the run within ~2 s.
            quick = failed is not None and not isinstance(failed, RuntimeError) or len(world.alive) < world.n
            await world.stop_agents(timeout_s=1.0 if quick else 10.0)
            for partial in [o.res for o in observers or [] if failed is not None
                            and isinstance(getattr(o, "res", None), RunResult)]:
                _add_counts(partial, world, hooks)  # an interrupted run's partial result (world/runs/partial.py)
        if isinstance(res, RunResult):
            _add_counts(res, world, hooks)
            skipped = res.extra["dropped"].get("obs:overflow", 0)
            if sc.sim.clock == "realtime" and skipped > 0.05 * sc.swarm.n * sc.sim.steps:
                log.warning("realtime: the agents skipped %d of %d observations: the %g Hz clock outruns them "
                            "(lower sim.realtime_hz, or give them more CPU)", skipped, sc.swarm.n * sc.sim.steps,
                            sc.sim.realtime_hz)
        return res
