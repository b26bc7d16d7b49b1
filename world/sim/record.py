"""The run record every engine fills: ``Frame`` (one recorded step, for observers), ``RunResult``
(the whole run), ``record`` (one step into both), the metrics ``Recorder`` a scenario asks for, and the
per-step law reports and pictures observers may ask for.

Pure: no transport, no files; the batch engine, the world server, the vehicles engine, the dashboard,
the plots and the run outputs all read these types from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from agent.control.decide import DecideConfig
from agent.laws import get_law
from agent.partition.runtime import Partitioner
from agent.tick import Rows
from world.scenario import Scenario, flocking_params
from world.sim.metrics import Recorder
from world.sim.physics import TargetPath, obstacle_arrays
from world.sim.sensors import target_truth

__all__ = ["Progress", "Frame", "Observer", "RunResult", "make_recorder", "record", "law_reports", "law_layers",
           "partition_stats"]

Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class Frame:
    """One recorded step, handed to observers (dashboard, recorders) by either engine."""

    step: int
    t_s: float
    q: np.ndarray
    """(n, dim) ground-truth positions [m]."""
    p: np.ndarray
    """(n, dim) ground-truth velocities [m/s]."""
    targets: list[tuple[np.ndarray, np.ndarray] | None]
    """(q, p) per target, None while absent."""
    row: dict[str, float]
    """The metrics row of this step (world/sim/metrics.py Recorder)."""
    groups: np.ndarray | None = None
    """(n,) target/group index per agent, when groups exist."""
    predators: list[tuple[np.ndarray, np.ndarray] | None] | None = None
    """(q, p) per predator, None while absent (Chapter 5; None: the scenario has none)."""
    law: list[dict[str, float]] | None = None
    """Each agent's report of its law state (``LawBase.belief``: e.g. Chapter 5's chosen safe
    place and the safe places it knows), when the engine has them (None: it has not)."""
    layers: dict[str, np.ndarray] | None = None
    """Per-cell pictures of the law state (``LawBase.layers``: Chapter 6's built map and its
    confidence), when the engine has them."""


Observer = Callable[[Frame], None]


@dataclass
class RunResult:
    scenario: Scenario
    engine: str
    wall_s: float
    recorder: Recorder
    t_s: list[float] = field(default_factory=list)
    positions: list[np.ndarray] = field(default_factory=list)
    """Recorded ground-truth positions, one (n, dim) array per recorded step."""
    targets: list[list[list[float] | None]] = field(default_factory=list)
    """Recorded target positions per recorded step (None: absent)."""
    final_q: np.ndarray | None = None
    final_p: np.ndarray | None = None
    extra: dict[str, object] = field(default_factory=dict)
    observers: list[Observer] = field(default_factory=list)
    """Called at every recorded step (outside the control loop's maths)."""
    groups: list[np.ndarray] = field(default_factory=list)
    """Recorded group (tracked target index) per agent, one (n,) array per recorded step."""
    rows: Rows | None = None
    """Batch engine: the agents' state after the last tick (law memories, beliefs)."""
    predators: list[list[list[float] | None]] = field(default_factory=list)
    """Recorded predator positions per recorded step (None: absent); empty without predators."""

    def __post_init__(self) -> None:
        for obs in self.observers:  # an observer that wants the result itself (world/runs/partial.py Capture)
            bind = getattr(obs, "bind_result", None)
            if bind is not None:
                bind(self)


def make_recorder(sc: Scenario) -> Recorder:
    centers, radii = obstacle_arrays(sc)
    prm = flocking_params(sc)
    gate = tuple(sc.metrics.gate.obstacles) if sc.metrics.gate is not None else None
    return Recorder(r_m=prm.r_m, d_m=prm.d_m, r_prime_m=prm.r_prime_m, collision_m=sc.metrics.collision_distance_m,
                    centers=centers, radii=radii, gate=gate,
                    gate_after_s=sc.metrics.gate.after_s if sc.metrics.gate is not None else 1.0,
                    from_s=sc.metrics.from_s)


def record(res: RunResult, step: int, t_s: float, q: np.ndarray, p: np.ndarray, paths: list[TargetPath],
           extra: dict[str, float] | None = None, groups: np.ndarray | None = None,
           predators: list[tuple[np.ndarray, np.ndarray] | None] | None = None,
           law: Callable[[], list[dict[str, float]] | None] | None = None,
           layers: Callable[[], dict[str, np.ndarray] | None] | None = None) -> None:
    """Record one step; ``law`` / ``layers``: each agent's law report and the law's per-cell
    pictures, asked only when observers listen."""
    truth = target_truth(paths, t_s)
    active = [tr for tr in truth if tr is not None]
    tq = active[0][0] if active else None  # CoM error against the lowest-index present target
    if groups is not None and len(paths) > 1:
        extra = dict(extra or {})
        for g, tr in enumerate(truth):
            members = np.asarray(groups) == g
            extra[f"size_g{g}"] = float(members.sum())
            extra[f"com_error_g{g}"] = (float(np.linalg.norm(q[members].mean(axis=0) - tr[0]))
                                        if tr is not None and members.any() else float("nan"))
    row = res.recorder.observe(step, t_s, q, p, tq, extra)
    res.t_s.append(t_s)
    res.positions.append(q.copy())
    res.targets.append([tr[0].tolist() if tr is not None else None for tr in truth])
    if groups is not None:
        res.groups.append(np.asarray(groups).copy())
    if predators is not None:
        res.predators.append([None if tr is None else tr[0].tolist() for tr in predators])
    if res.observers:
        frame = Frame(step, t_s, q.copy(), p.copy(), truth, row, None if groups is None else np.asarray(groups).copy(),
                      predators, law() if law is not None else None, layers() if layers is not None else None)
        for obs in res.observers:
            obs(frame)


def law_reports(cfg: DecideConfig, rows: Rows, tick: int) -> Callable[[], list[dict[str, float]] | None]:
    """Every row's report of the law that runs at ``tick`` (for observers: the dashboard)."""
    def reports() -> list[dict[str, float]] | None:
        name = cfg.law_at(max(tick, 0))
        memory = rows.memory.get(name)
        if memory is None:
            return None
        law = get_law(name)
        return [law.belief(memory, i) for i in range(len(rows.ids))]

    return reports


def law_layers(cfg: DecideConfig, rows: Rows, tick: int) -> Callable[[], dict[str, np.ndarray] | None]:
    """The per-cell pictures of the law that runs at ``tick`` (for observers: the dashboard)."""
    def layers() -> dict[str, np.ndarray] | None:
        name = cfg.law_at(max(tick, 0))
        return get_law(name).layers(rows.memory.get(name)) or None

    return layers


def partition_stats(parts: list[Partitioner]) -> dict[str, object]:
    """Cost of the partition protocol (a distributed algorithm's cost is part of its result)."""
    agents = [p.agent for p in parts if p.agent is not None]
    return {
        "method": parts[0].cfg.method,
        "events": max(p.events_started for p in parts),
        "rounds": max((p.rounds for p in parts), default=0),
        "messages": sum(p.messages for p in parts),
        "messages_by_kind": {k: sum(a.sent_by_kind.get(k, 0) for a in agents)
                             for k in sorted({k for a in agents for k in a.sent_by_kind})},
        "seed": next((a.id for a in agents if a.is_seed), None),
        "seeds": sorted(a.id for a in agents if a.is_seed),
        "rejected": sum(p.rejected for p in parts),
        "selected": sorted(p.id for p in parts if p.joined_events),
    }


