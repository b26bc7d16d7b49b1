"""Strict TOML scenario schema (contract: read by tools outside the repo).

A scenario is decoded into msgspec Structs with ``forbid_unknown_fields=True``: a typo
is an error naming the key. ``--set a.b=value`` overrides any key before validation.
See docs/scenarios.md for every field.

The tables an agent also reads are declared once, in the agent package, and extended or
reused here: ``[control]`` (agent.control.flocking.FlockingParams -> agent.config.LawConfig
-> Control), ``[[control.schedule]]`` (agent.config.SchedulePhase), ``[partition]``
(agent.config.PartitionSpec), ``[radio]`` loss and ``[[radio.partitions]]``
(agent.core.radio.LinkLoss, RadioPartition). world/to_agent.py maps a scenario onto an
agent's config.
"""

from __future__ import annotations

import difflib
import math
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from agent.config import ConfigError, LawConfig, PartitionSpec, convert_strict, override_keys, toml_with_overrides
from agent.config import SchedulePhase as Phase
from agent.config import apply_override as _apply_override
from agent.core.radio import LinkLoss, RadioPartition, delay_problem, partition_problem
from agent.learning.params import LearningParams
from agent.mapping.params import Grid, MappingParams
import agent.laws as registry
from agent.mapping.law import MAPPING_LAWS

__all__ = [
    "Scenario",
    "ScenarioError",
    "load_scenario",
    "load_any_scenario",
    "scenario_names",
    "apply_override",
    "flocking_params",
    "Control",
    "Phase",
    "Partition",
    "Radio",
    "RadioPartition",
    "Field",
    "Fault",
]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming the key."""


class _S(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    pass


Vec = list[float]
NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Pos = Annotated[float, msgspec.Meta(gt=0)]


class Sim(_S):
    dt_s: Pos = 0.002
    """Integration step [s] (the dissertation's Delta_t)."""
    steps: Annotated[int, msgspec.Meta(ge=1)] = 1000
    dim: Literal[2, 3] = 2
    record_every: Annotated[int, msgspec.Meta(ge=1)] = 10
    """Record metrics/timeseries every this many steps."""
    clock: Literal["lockstep", "realtime"] = "lockstep"
    realtime_hz: Pos = 50.0
    """Tick rate of the realtime clock [Hz]."""


class Swarm(_S):
    n: Annotated[int, msgspec.Meta(ge=1, le=100000)] = 20
    init: Literal["uniform_box", "grid", "positions"] = "uniform_box"
    positions_m: list[Vec] = msgspec.field(default_factory=list)
    """init = 'positions': one start position per agent (e.g. the CF test's graph)."""
    box_min_m: Vec = msgspec.field(default_factory=lambda: [0.0, 0.0])
    box_max_m: Vec = msgspec.field(default_factory=lambda: [90.0, 90.0])
    init_speed_mps: NonNeg = 0.0
    """Initial speeds are uniform in [-init_speed, init_speed] per axis (0: at rest)."""


class Control(LawConfig, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The ``[control]`` table. Every gain (d_m, k, c1_*, c2_*, K*, ...) and its default is
    declared once, in ``agent.control.flocking.FlockingParams``; the law, lambda1, p_max_mps
    and the schedule in ``agent.config.LawConfig``. Only the single-sensor law's target-speed
    settings are scenario-only (an agent gets the resolved speed)."""

    target_speed_mode: Literal["true", "literal"] = "true"
    """Single-sensor law: 'literal' uses the dissertation's |p_mt| = |[3, 3]| with heading
    theta_mt (Section 2.1.3); 'true' uses the target's real velocity."""
    literal_target_velocity_mps: Vec = msgspec.field(default_factory=lambda: [3.0, 3.0])


class Target(_S):
    kind: Literal["sine", "circle", "line", "static", "path", "boustrophedon"]
    sensed_by: Literal["all", "informed"] = "all"
    """'informed': only the agents chosen by [informed] (at the target's appearance) sense it."""
    offset_m: Vec | None = None
    """sine: q = offset + velocity t + amplitude sin(omega t + phase)."""
    velocity_mps: Vec | None = None
    """sine and line: constant drift velocity."""
    amplitude_m: Vec | None = None
    omega_rps: float = 1.0
    phase_rad: float = 0.0
    center_m: Vec | None = None
    """circle: q = [cx - R cos(omega t + phase), cy + R sin(omega t + phase), (cz)]."""
    radius_m: Pos | None = None
    start_m: Vec | None = None
    """line: q = start + velocity t."""
    pos_m: Vec | None = None
    """static: fixed position."""
    waypoints_m: list[Vec] | None = None
    """path: piecewise-linear through waypoints at times_s (held at both ends)."""
    times_s: list[float] | None = None
    speed_mps: Pos = 1.0
    """boustrophedon: the virtual leader's speed along its lawn-mower path over [field] (Section 6.4)."""
    overlap: Annotated[float, msgspec.Meta(ge=0, lt=1)] = 0.25
    """boustrophedon: lanes are (1 - overlap) 2 (R + r^s) apart (agent/mapping/path.py)."""
    appear_s: NonNeg = 0.0
    disappear_s: float = math.inf


class Field(Grid, forbid_unknown_fields=True, kw_only=True):
    """The ``[field]`` table (Chapter 6): F = constant + sum_j theta_j phi_j (6.1)-(6.2) over the
    grid (min_m, max_m, cells: declared with the agent, agent/mapping/params.py ``Grid``).
    phi_j is the bivariate normal density with mean means_m[j] and covariance
    [[sx^2, c sx sy], [c sx sy, sy^2]] (sigmas_m[j] = [sx, sy], correlation[j] = c): the
    exponent is -1/2 (z - mu)^T C^-1 (z - mu) (the printed one is garbled)."""

    theta: list[float] = msgspec.field(default_factory=list)
    """Theta of (6.1): the weight of each density."""
    means_m: list[Vec] = msgspec.field(default_factory=list)
    """[mu_x, mu_y] of each density [m]."""
    sigmas_m: list[Vec] = msgspec.field(default_factory=list)
    """[sigma_x, sigma_y] of each density [m]."""
    correlation: list[float] = msgspec.field(default_factory=list)
    """c_j^0 of each covariance (|c| < 1)."""
    constant: float = 0.0
    """A constant added everywhere (ours: the CF test's single cell of truth 50)."""


class Informed(_S):
    """Which agents sense targets with sensed_by = 'informed' (Section 3.1)."""

    count: Annotated[int, msgspec.Meta(ge=1)] = 2
    select: Literal["closest", "ids"] = "closest"
    """'closest': the count agents closest to the target when it appears; 'ids': these ids."""
    ids: list[int] = msgspec.field(default_factory=list)


Partition = PartitionSpec
"""The ``[partition]`` table (declared with the agent config: agent/config.py ``PartitionSpec``)."""


class Obstacle(_S):
    center_m: Vec
    radius_m: Pos


class Radio(LinkLoss, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The ``[radio]`` table: the range here; loss, loss_exponent, ``[[radio.partitions]]``
    (start_s, end_s, ids or point_m + normal_m), delay_ticks and delay_jitter_ticks are declared
    in agent/core/radio.py ``LinkLoss``, which an agent config's ``[radio]`` uses too."""

    range_m: Pos | None = None
    """Communication range [m]; None: equal to the interaction range r = k d."""
    gate: Literal["true", "estimated"] = "true"
    """Who is a neighbour under sensor noise. 'true' (default): a message arrives when the TRUE
    distance is <= the range, and the agent keeps it when its ESTIMATED distance is <= r as well.
    'estimated' (the dissertation's Figure 4.1): only the estimated distance gates; the radio
    reaches r plus six standard deviations of the distance estimate's error (r + 2 sqrt(dim)
    noise_bound_m for bounded noise), beyond which an estimate <= r does not occur."""


class Sensing(MappingParams, forbid_unknown_fields=True, kw_only=True):
    """The ``[sensing]`` table. The Chapter 6 keys (cell_range_m, c_v, filter, fusion, cf_rounds,
    measure_every, c1_w, c2_w, confidence_low/high, confidence_scale, c_att, c_rep, c_dist, h_active) are declared
    with the agent (agent/mapping/params.py ``MappingParams``)."""

    target_range_m: float = math.inf
    """An agent senses a target within this distance; others learn of it by relaying."""
    obstacle_range_m: float = math.inf
    """An agent is told about obstacles whose boundary is within this distance."""
    noise_model: Literal["gaussian", "bounded"] = "gaussian"
    """Sensor noise (world/sim/noise.py): 'gaussian' uses the *_sigma_* keys, 'bounded' the *_bound_* keys."""
    noise_pos_sigma_m: NonNeg = 0.0
    """Gaussian: std of each component of the agent's own position error."""
    noise_vel_sigma_mps: NonNeg = 0.0
    """Gaussian: std of each component of the agent's own velocity error."""
    noise_target_sigma_m: NonNeg = 0.0
    """Gaussian: std of each component of the error on a sensed target's position."""
    noise_target_vel_sigma_mps: NonNeg = 0.0
    """Gaussian: std of each component of the error on a sensed target's velocity."""
    noise_bound_m: NonNeg = 0.0
    """Bounded: position errors (own and target) are uniform in the ball ||eps|| <= this (r_w)."""
    noise_vel_bound_mps: NonNeg = 0.0
    """Bounded: velocity errors (own and target) are uniform in the ball ||eps|| <= this."""
    relay: bool = True
    """Neighbours relay target estimates (Section 2.2.2); false: only own sensing counts."""
    belief_timeout_s: float = math.inf
    """Forget a target estimate this long after it was sensed."""
    predator_range_m: Pos = 60.0
    """R2 of Section 5.3.1: an agent senses a predator within this distance (Chapter 5)."""


class Predator(_S):
    """A predator (Section 5.3.1): spawns outside the network and heads for its centre, faster
    than the prey. The world moves it; agents sense it within ``sensing.predator_range_m``."""

    speed_mps: Pos = 40.0
    """Constant speed [m/s] (faster than the prey)."""
    appear_s: NonNeg = 0.0
    """When it spawns [s]."""
    disappear_s: float = math.inf
    spawn_distance_m: Pos = 120.0
    """Spawn point: this far from the prey's true centroid at appear_s [m]."""
    bearing_deg: float | None = None
    """Direction of the spawn point from the centroid [deg, counter-clockwise from +x]; None:
    drawn uniformly from the world's stream (seed, predator index, episode)."""


class Episodes(_S):
    """Learning episodes (``swarm learn``, Chapter 5): what changes from one to the next."""

    count: Annotated[int, msgspec.Meta(ge=1)] = 1
    """Episodes ``swarm learn`` runs unless --episodes says otherwise."""
    random_obstacles: Annotated[int, msgspec.Meta(ge=0)] = 0
    """Per episode, this many obstacles at random, replacing [[obstacles]] (0: keep those)."""
    obstacle_radius_m: list[float] = msgspec.field(default_factory=lambda: [6.0, 12.0])
    """[min, max] radius of a random obstacle [m]."""
    obstacle_distance_m: list[float] = msgspec.field(default_factory=lambda: [50.0, 110.0])
    """[min, max] distance of a random obstacle's centre from the deployment box's centre [m]."""


class Gate(_S):
    """The obstacle gap: agents past the line through two obstacle centres."""

    obstacles: list[int] = msgspec.field(default_factory=lambda: [0, 1])
    after_s: NonNeg = 1.0
    """Summary key past_gap_after_target counts agents past the gap this long after the target."""


class Metrics(_S):
    collision_distance_m: Pos = 0.5
    """Two agents closer than this count as a collision."""
    from_s: NonNeg = 0.0
    """Summary keys *_from (connectivity_min_from, connected_fraction_from) cover t >= from_s."""
    tracking_threshold_m: Pos = 5.0
    """Theta_T: a group tracks its target once ||CoM - target|| <= this (t_T, D_tt)."""
    formation_threshold_m2: Pos = 1.0
    """Theta_F: a group is formed once the variance of its neighbour distances <= this (t_F)."""
    gate: Gate | None = None
    cf_test_iterations: Annotated[int, msgspec.Meta(ge=0, le=100000)] = 0
    """> 0: the consensus-filter test of 6.6.1 on the initial deployment (world/sim/cf_reference.py),
    this many iterations per filter (summary key ``filters``)."""


class Process(_S):
    agents_per_process: Annotated[int, msgspec.Meta(ge=1)] = 1
    startup_timeout_s: Pos = 120.0
    round_deadline_s: Pos = 10.0
    """Lockstep: a neighbour still missing after recovery for this long is dropped."""
    recovery_after_s: Pos = 1.0
    """Lockstep: ask a silent neighbour's history queryable after this long."""
    lease_ms: Annotated[int, msgspec.Meta(ge=500)] | None = None
    """Zenoh link lease of the agent processes [ms] (None: Zenoh's 10000): a hung (frozen) agent
    is noticed as gone after this long."""
    site_routers: Annotated[int, msgspec.Meta(ge=1, le=64)] = 1
    """1: one router for everyone. S > 1: the launcher's router becomes the core (the world's), and
    S site routers, each its own process, are chained to it; the agent processes are spread over
    the sites by start position (a multi-site deployment on loopback, docs/deployment.md)."""
    loss_confirm_s: Annotated[float, msgspec.Meta(ge=0.0, le=60.0)] = 1.0
    """The world reports an agent lost only once its liveliness token has stayed gone this long
    [s, wall clock] (the others go on without it at once); a token back sooner is a blip,
    counted in metrics.json ``liveliness_blips``. Keep it below the lease."""


class Fault(_S):
    """One ``[[faults]]`` entry: something that goes wrong at ``at_s`` (simulated time) in a
    processes-engine run (world/engines/faults.py; docs/scenarios.md). Faults act on OS processes: the
    launcher gives the agents of each kill or freeze fault processes of their own."""

    kind: Literal["kill", "freeze", "radio_cut", "restart_world", "restart_router"]
    at_s: NonNeg
    ids: list[int] = msgspec.field(default_factory=list)
    """kill, freeze: these agents (or give ``fraction``)."""
    fraction: Annotated[float, msgspec.Meta(gt=0, le=1)] | None = None
    """kill, freeze: instead of ids, round(fraction n) agents drawn from the scenario's seed."""
    signal: Literal["KILL", "TERM"] = "KILL"
    """kill: SIGKILL (kill -9: no goodbye) or SIGTERM (the agent stops cleanly)."""
    duration_s: Pos | None = None
    """freeze (SIGSTOP ... SIGCONT), radio_cut: how long [s, simulated time]."""
    groups: list[list[int]] = msgspec.field(default_factory=list)
    """radio_cut: no link between agents of different groups (agents in none form one more group)."""


class Scenario(_S):
    name: str
    description: str = ""
    chapter: int = 2
    seed: int = 0
    sim: Sim = msgspec.field(default_factory=Sim)
    swarm: Swarm = msgspec.field(default_factory=Swarm)
    control: Control = msgspec.field(default_factory=Control)
    targets: list[Target] = msgspec.field(default_factory=list)
    obstacles: list[Obstacle] = msgspec.field(default_factory=list)
    predators: list[Predator] = msgspec.field(default_factory=list)
    learning: LearningParams = msgspec.field(default_factory=LearningParams)
    episodes: Episodes = msgspec.field(default_factory=Episodes)
    informed: Informed = msgspec.field(default_factory=Informed)
    field: Field | None = None
    """Chapter 6: the scalar field to map (None: no measurements)."""
    partition: Partition = msgspec.field(default_factory=Partition)
    radio: Radio = msgspec.field(default_factory=Radio)
    sensing: Sensing = msgspec.field(default_factory=Sensing)
    metrics: Metrics = msgspec.field(default_factory=Metrics)
    process: Process = msgspec.field(default_factory=Process)
    faults: list[Fault] = msgspec.field(default_factory=list)
    """Processes engine: faults injected during the run (world/engines/faults.py)."""

    @property
    def r_m(self) -> float:
        return self.control.k * self.control.d_m

    @property
    def radio_range_m(self) -> float:
        if self.radio.gate == "estimated":
            sn = self.sensing
            if sn.noise_model == "bounded":
                return self.r_m + 2.0 * math.sqrt(self.sim.dim) * sn.noise_bound_m
            return self.r_m + 6.0 * math.sqrt(2.0) * sn.noise_pos_sigma_m  # both positions noisy
        return self.radio.range_m if self.radio.range_m is not None else self.r_m


_REQUIRED = {
    "sine": ("offset_m", "velocity_mps", "amplitude_m"),
    "circle": ("center_m", "radius_m"),
    "line": ("start_m", "velocity_mps"),
    "static": ("pos_m",),
    "path": ("waypoints_m", "times_s"),
    "boustrophedon": (),
}


def _validate(sc: Scenario) -> None:

    dim = sc.sim.dim

    def vec(key: str, v: Vec | None) -> None:
        if v is not None and len(v) != dim:
            raise ScenarioError(f"{key}: expected {dim} components (sim.dim = {dim}), got {len(v)}")

    vec("swarm.box_min_m", sc.swarm.box_min_m)
    vec("swarm.box_max_m", sc.swarm.box_max_m)
    if any(lo > hi for lo, hi in zip(sc.swarm.box_min_m, sc.swarm.box_max_m)):
        raise ScenarioError("swarm.box_min_m: must be <= swarm.box_max_m on every axis")
    try:
        sc.control.check()  # law, schedule, a <= b, the Shrink design range: the agent's own checks
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    if sc.informed.select == "ids" and any(not 0 <= i < sc.swarm.n for i in sc.informed.ids):
        raise ScenarioError(f"informed.ids: ids must be in 0..{sc.swarm.n - 1}")
    for idx, t in enumerate(sc.targets):
        for f in _REQUIRED[t.kind]:
            if getattr(t, f) is None:
                raise ScenarioError(f"targets[{idx}].{f}: required for kind {t.kind!r}")
        for f in ("offset_m", "velocity_mps", "amplitude_m", "start_m", "pos_m"):
            vec(f"targets[{idx}].{f}", getattr(t, f))
        if t.center_m is not None and len(t.center_m) not in (2, dim):
            raise ScenarioError(f"targets[{idx}].center_m: expected 2 or {dim} components")
        if t.kind == "path":
            assert t.waypoints_m is not None and t.times_s is not None
            if len(t.waypoints_m) != len(t.times_s) or not t.times_s:
                raise ScenarioError(f"targets[{idx}].times_s: one time per waypoint needed")
            if any(b <= a for a, b in zip(t.times_s, t.times_s[1:])):
                raise ScenarioError(f"targets[{idx}].times_s: must increase strictly")
            for w, wp in enumerate(t.waypoints_m):
                vec(f"targets[{idx}].waypoints_m[{w}]", wp)
        if t.disappear_s <= t.appear_s:
            raise ScenarioError(f"targets[{idx}].disappear_s: must be after appear_s")
    for idx, o in enumerate(sc.obstacles):
        vec(f"obstacles[{idx}].center_m", o.center_m)
    if sc.metrics.gate is not None:
        g = sc.metrics.gate.obstacles
        if len(g) != 2 or any(not 0 <= k < len(sc.obstacles) for k in g):
            raise ScenarioError("metrics.gate.obstacles: two valid obstacle indices needed")
    if sc.control.law == "potential_field" and dim != 2:
        raise ScenarioError("sim.dim: the potential_field law (2.6-2.11) is planar; use dim = 2")
    if sc.sensing.obstacle_range_m < sc.control.r_prime_ratio * sc.r_m:
        raise ScenarioError("sensing.obstacle_range_m: must be >= r' = r_prime_ratio * k * d_m (the beta "
                            "term looks that far; the batch engine assumes it)")
    _validate_noisy(sc)
    if sc.partition.method.startswith("sggp") and sc.sim.clock == "realtime":
        raise ScenarioError("partition.method: sggp runs its rounds in lockstep only (sim.clock = 'lockstep')")
    if sc.radio.gate == "estimated" and sc.radio.range_m is not None:
        raise ScenarioError("radio.gate = 'estimated' sets the radio's reach itself: leave radio.range_m unset")
    if not sc.sensing.belief_timeout_s >= 0:
        raise ScenarioError("sensing.belief_timeout_s: must be >= 0 (0: only while sensed; inf: never forget)")
    if sc.control.law in registry.NEEDS_TARGET and not sc.targets:
        raise ScenarioError(f"targets: law {sc.control.law!r} needs at least one target")
    _validate_predators(sc)
    _validate_field(sc)
    _validate_faults(sc)


_FAULT_NEEDS = {"kill": "ids", "freeze": "ids", "radio_cut": "groups"}


def _validate_faults(sc: Scenario) -> None:
    """``[[faults]]``: who, when, for how long; each error names the entry and the key."""
    n, end_s = sc.swarm.n, sc.sim.steps * sc.sim.dt_s
    for idx, f in enumerate(sc.faults):
        key = f"faults[{idx}]"
        if f.at_s >= end_s:
            raise ScenarioError(f"{key}.at_s: {f.at_s:g} s is not before the run's end "
                                f"(sim.steps * sim.dt_s = {end_s:g} s)")
        ids = [i for g in f.groups for i in g] if f.kind == "radio_cut" else list(f.ids)
        bad = [i for i in ids if not 0 <= i < n]
        if bad:
            raise ScenarioError(f"{key}.{_FAULT_NEEDS[f.kind]}: ids {bad[:5]} outside 0..{n - 1} (swarm.n = {n})")
        if f.kind in ("kill", "freeze"):
            if bool(f.ids) == (f.fraction is not None):
                raise ScenarioError(f"{key}: kind {f.kind!r} needs exactly one of ids or fraction")
            if f.fraction is not None and round(f.fraction * n) < 1:
                raise ScenarioError(f"{key}.fraction: {f.fraction:g} of {n} agents is none; raise it")
        elif f.ids or f.fraction is not None:
            raise ScenarioError(f"{key}.ids: kind {f.kind!r} takes no ids or fraction")
        if f.kind in ("freeze", "radio_cut") and f.duration_s is None:
            raise ScenarioError(f"{key}.duration_s: kind {f.kind!r} needs a duration [s]")
        if f.kind not in ("freeze", "radio_cut") and f.duration_s is not None:
            raise ScenarioError(f"{key}.duration_s: kind {f.kind!r} takes no duration")
        if f.kind == "radio_cut":
            if not f.groups or len(set(ids)) != len(ids):
                raise ScenarioError(f"{key}.groups: give one or more disjoint lists of agent ids")
            if sc.sim.clock != "lockstep":
                raise ScenarioError(f"{key}.kind: radio_cut edits the world's link sets: lockstep only "
                                    "(realtime: use [[radio.partitions]])")
        elif f.groups:
            raise ScenarioError(f"{key}.groups: only kind 'radio_cut' takes groups")
        if f.kind != "kill" and f.signal != "KILL":
            raise ScenarioError(f"{key}.signal: only kind 'kill' takes a signal")


def _validate_field(sc: Scenario) -> None:
    """Chapter 6: the field, its grid, the mapping laws, the boustrophedon leader, start positions."""

    if sc.swarm.init == "positions":
        if len(sc.swarm.positions_m) != sc.swarm.n:
            raise ScenarioError(f"swarm.positions_m: need one position per agent ({sc.swarm.n}), got "
                                f"{len(sc.swarm.positions_m)}")
        for i, pos in enumerate(sc.swarm.positions_m):
            if len(pos) != sc.sim.dim:
                raise ScenarioError(f"swarm.positions_m[{i}]: expected {sc.sim.dim} components")
    laws = {sc.control.law, *(ph.law for ph in sc.control.schedule)}
    f = sc.field
    if f is None:
        if laws & MAPPING_LAWS.keys():
            raise ScenarioError(f"field: law {sc.control.law!r} maps a scalar field; add a [field] table")
        if any(t.kind == "boustrophedon" for t in sc.targets):
            raise ScenarioError("targets: kind 'boustrophedon' covers the [field]; add a [field] table")
        return
    if sc.sim.dim != 2:
        raise ScenarioError("field: the scalar field is planar; use sim.dim = 2")
    problem = f.problem()
    if problem is not None:
        raise ScenarioError(f"field.{problem}")
    k = len(f.theta)
    for key in ("means_m", "sigmas_m", "correlation"):
        if len(getattr(f, key)) != k:
            raise ScenarioError(f"field.{key}: need one entry per theta ({k}), got {len(getattr(f, key))}")
    for j in range(k):
        if len(f.means_m[j]) != 2:
            raise ScenarioError(f"field.means_m[{j}]: expected [mu_x, mu_y]")
        if len(f.sigmas_m[j]) != 2 or min(f.sigmas_m[j]) <= 0:
            raise ScenarioError(f"field.sigmas_m[{j}]: expected [sigma_x, sigma_y] > 0")
        if not -1.0 < f.correlation[j] < 1.0:
            raise ScenarioError(f"field.correlation[{j}]: must be in (-1, 1) (C_j positive definite)")
    if sc.sensing.confidence_high < sc.sensing.confidence_low:
        raise ScenarioError("sensing.confidence_high: must be >= sensing.confidence_low (W_d^H >= W_d^L)")


def _validate_predators(sc: Scenario) -> None:
    """Chapter 5: predators, R2 >= R1 = r', episodes."""
    r_prime = sc.control.r_prime_ratio * sc.r_m
    if sc.predators and sc.sensing.predator_range_m < r_prime:
        raise ScenarioError(f"sensing.predator_range_m: the detection range R2 must be >= R1 = r' = {r_prime:g} m "
                            "(a predator is repelled within r', so it must be sensed there)")
    for idx, pr in enumerate(sc.predators):
        if pr.disappear_s <= pr.appear_s:
            raise ScenarioError(f"predators[{idx}].disappear_s: must be after appear_s")
    if len(sc.predators) > sc.learning.max_predators and sc.control.law == "predator_avoidance":
        raise ScenarioError(f"learning.max_predators: {len(sc.predators)} predators but the state space counts "
                            f"at most {sc.learning.max_predators} (n_p is clipped): raise learning.max_predators")
    ep = sc.episodes
    for key, pair in (("obstacle_radius_m", ep.obstacle_radius_m), ("obstacle_distance_m", ep.obstacle_distance_m)):
        if len(pair) != 2 or not 0 < pair[0] <= pair[1]:
            raise ScenarioError(f"episodes.{key}: expected [min, max] with 0 < min <= max, got {pair}")


def _validate_noisy(sc: Scenario) -> None:
    """Chapter 4 keys: radio partitions and delay (the Shrink design range: LawConfig.check)."""
    problem = partition_problem(sc.radio.partitions, sc.swarm.n, sc.sim.dim) or delay_problem(sc.radio, sc.sim.clock)
    if problem is not None:
        raise ScenarioError(problem)


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``a.b.c=value`` (value parsed as TOML, else taken as a string) in place."""
    try:
        _apply_override(data, assignment)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None


def scenario_names() -> list[str]:
    pkg = resources.files("world") / "scenarios"
    return sorted(p.name[:-5] for p in pkg.iterdir() if p.name.endswith(".toml"))


def _read(name_or_path: str) -> tuple[str, str]:
    path = Path(name_or_path)
    if path.suffix == ".toml" and path.exists():
        return path.read_text(), str(path)
    base = name_or_path[:-5] if name_or_path.endswith(".toml") else name_or_path
    res = resources.files("world") / "scenarios" / f"{base}.toml"
    if res.is_file():
        return res.read_text(), base
    names = scenario_names()
    close = difflib.get_close_matches(Path(base).name, names, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]}?" if close else ""
    raise ScenarioError(f"scenario {name_or_path!r} not found{hint} (neither a file nor one of: {', '.join(names)})")


def _missing_key(msg: str, source: str) -> str:
    """msgspec's 'Object missing required field `n`' (at `$.swarm`: 'swarm: Object ...') as
    'SOURCE: swarm.n: missing (a required key)'; any other message unchanged."""
    head, sep, rest = msg.partition("Object missing required field `")
    if not sep or not (head == "" or head.endswith(": ")):
        return msg
    field = rest.split("`", 1)[0]
    where = head[:-2] + "." if head else ""
    return f"{source}: {where}{field}: missing (a required key)"


def load_scenario(name_or_path: str, overrides: list[str] = (), seed: int | None = None) -> Scenario:
    """Load a named scenario (package data) or a TOML path, apply overrides, validate."""
    text, source = _read(name_or_path)
    try:
        data = toml_with_overrides(text, list(overrides), name_or_path)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from None
    if "noise" in data:
        typed = next((k for k in override_keys(overrides) if k.split(".")[0] == "noise"), "noise")
        raise ScenarioError(f"{typed}: unknown key (noise.sigma and noise.bound are aliases of `swarm sweep --grid` "
                            "only; in a scenario set the sensing.noise_* keys)")
    if seed is not None:
        data["seed"] = seed
    try:
        sc = convert_strict(data, Scenario, override_keys(overrides))
    except ConfigError as exc:
        raise ScenarioError(_missing_key(str(exc), source)) from None
    _validate(sc)
    return sc


def load_any_scenario(spec: str, overrides: list[str] = ()) -> Scenario:
    """A scenario by name, .toml path, or a resolved .msgpack file (``msgspec.msgpack.encode(sc)``)."""
    if spec.endswith(".msgpack"):
        try:
            return msgspec.msgpack.decode(Path(spec).read_bytes(), type=Scenario)
        except (OSError, msgspec.DecodeError) as exc:
            raise ScenarioError(f"{spec}: {exc}") from None
    return load_scenario(spec, overrides)


def flocking_params(sc: Scenario):
    """The FlockingParams part of the scenario's [control] table (the table is a subclass)."""
    return sc.control.params
