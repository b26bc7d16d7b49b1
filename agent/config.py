"""What ONE agent needs to run, with no world types: ``AgentConfig``.

A robot installs only ``agent/``; it is started with an agent config (a TOML file written
by hand or by ``swarm agent-config SCENARIO``, or the msgpack file the launcher writes) and
builds its runtime settings with ``node_settings(cfg, run, agent_id)``. The simulator maps a
scenario onto this (world/to_agent.py ``agent_config``); nothing here imports world/.

Strict like a scenario: unknown keys, wrong types and out-of-range values are errors that
name the key (``control.k: Expected `float` > 1.0``).

``LawConfig`` is the part of a ``[control]`` table every agent runs: the law, its schedule
and, inherited from ``agent.control.flocking.FlockingParams``, every gain with its one
default. The scenario's ``[control]`` table (world/scenario.py ``Control``) extends it too.
"""

from __future__ import annotations

import tomllib
from functools import cached_property
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec

from agent.control.decide import DecideConfig
from agent.control.flocking import FlockingParams, gains_of
from agent.laws import LAW_NAMES, NEEDS_GLOBAL_COM
from agent.core.radio import LinkLoss, MessageLoss, build_radio_model, delay_problem, partition_problem
from agent.mapping.law import MAPPING_LAWS
from agent.core.rng import agent_rng
from agent.learning.params import LearningParams
from agent.mapping.params import Grid, MappingParams
from agent.partition.runtime import PartitionConfig
from agent.runtime.node import NodeSettings

__all__ = [
    "AgentConfig", "AgentControl", "LawConfig", "SchedulePhase", "PartitionSpec", "ConfigError", "CELL_MARGIN",
    "node_settings", "decide_config", "message_loss", "load_agent_config", "parse_agent_config",
    "dump_agent_config", "apply_override", "convert_strict", "toml_with_overrides", "config_hash", "config_fields",
]

NonNeg = Annotated[float, msgspec.Meta(ge=0)]
Pos = Annotated[float, msgspec.Meta(gt=0)]

CELL_MARGIN = 0.25
"""Default listen radius = comm range * (1 + CELL_MARGIN): subscriptions run ahead of motion."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message is one line naming the key."""


class SchedulePhase(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """One entry of ``[[control.schedule]]``."""

    until_s: NonNeg
    """This law runs while t < until_s (phases in increasing order, then control.law)."""
    law: str


GAIN_PRESETS: dict[str, dict[str, float | bool]] = {
    "dissertation": {},
    "robot": {"c1_alpha": 5.0, "c1_beta": 50.0, "c1_mt": 0.5, "c1_sc": 0.5, "c1_mc": 0.5, "extrapolate_states": True},
}
"""``control.gains``: a named set of gains; keys given in ``[control]`` win over the preset.
``robot``: no collision at 10, 20 and 50 Hz with 0, 50 and 100 ms of latency in robots_lab (4
seeds each), with the latency compensation on (the sweep in docs/protocol.md, "Gains for real
robots"); ``dissertation``: the FlockingParams defaults (Chapter 2), which collide at robot
scale at every rate tried."""


def apply_gain_preset(data: dict[str, Any]) -> None:
    """Fill ``data['control']`` from its ``gains`` preset (in place; explicit keys are kept)."""
    ctl = data.get("control") if isinstance(data, dict) else None
    if not isinstance(ctl, dict) or "gains" not in ctl:
        return
    preset = GAIN_PRESETS.get(ctl["gains"]) if isinstance(ctl["gains"], str) else None
    if preset is None:
        raise ConfigError(f"control.gains: unknown preset {ctl['gains']!r}; known: {', '.join(GAIN_PRESETS)}")
    for key, value in preset.items():
        ctl.setdefault(key, value)


class LawConfig(FlockingParams, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """The law an agent runs, when, and with which gains (the FlockingParams fields)."""

    law: str = "multi_com"
    gains: Literal["dissertation", "robot"] = "dissertation"
    """A named set of gains filled in before decoding (``GAIN_PRESETS``); keys given win."""
    """One of agent.control registry names (no_com, single_com, multi_com, potential_field, ...)."""
    lambda1: Pos = 9.0
    """Potential-field gain (2.6), single-sensor law only."""
    p_max_mps: NonNeg | None = None
    """Speed cap ||p_mt^max|| of (2.9), single-sensor law only (None: no cap)."""
    velocity_command: Literal["literal", "exact"] = "literal"
    """Single-sensor law: how the commanded velocity p_r becomes an acceleration on the double
    integrator. 'literal': u = (p_r - p) / dt, the velocity reaches p_r at the end of the step, so
    the position moves with (p + p_r) / 2, half a step late. 'exact': u = 2 (p_r - p) / dt, the
    position moves exactly p_r dt per step, as a velocity-commanded sensor would (the velocity
    state then alternates around p_r; the law does not read it)."""
    schedule: list[SchedulePhase] = msgspec.field(default_factory=list)
    """Laws that run before ``law``, e.g. a rendezvous with no_com (Algorithm 3, option 2)."""
    extrapolate_states: bool = False
    """Advance each neighbour's heard position by its velocity over the state's age
    (q_j + p_j age dt) before the law runs: the latency compensation of a delayed radio
    (``radio.delay_ticks``) or a realtime network. False: use states as heard."""

    @cached_property
    def params(self) -> FlockingParams:
        """The gains alone, as a FlockingParams (hashable: no lists)."""
        return FlockingParams(**gains_of(self))

    def check(self) -> None:
        """Rules across keys (ranges are checked by decoding); raises ConfigError naming the key."""
        if self.law not in LAW_NAMES:
            raise ConfigError(f"control.law: unknown law {self.law!r}; known: {', '.join(LAW_NAMES)}")
        for idx, ph in enumerate(self.schedule):
            if ph.law not in LAW_NAMES:
                raise ConfigError(f"control.schedule[{idx}].law: unknown law {ph.law!r}")
            if idx and ph.until_s <= self.schedule[idx - 1].until_s:
                raise ConfigError(f"control.schedule[{idx}].until_s: phases must be in increasing order")
        if self.a > self.b:
            raise ConfigError("control.a: must be <= control.b (phi(0) = 0 needs 0 < a <= b, eq. 2.26)")
        if "multi_com_shrink" in {self.law, *(ph.law for ph in self.schedule)}:
            r_w = self.r_w_m
            if not 0.0 < 4.0 * r_w < self.r_m:
                raise ConfigError(f"control.r_w_m: multi_com_shrink needs 0 < r_w < r / 4 (2 r_w < d = r - 2 r_w, "
                                  f"eq. 4.10); got r_w = {r_w}, r = {self.r_m:g}")


class AgentControl(LawConfig, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """An agent config's ``[control]``: the law config plus what the scenario resolves elsewhere."""

    literal_target_speed_mps: NonNeg | None = None
    """Potential-field law: use this |p_mt| with the target's heading instead of its real speed
    (the scenario's target_speed_mode = 'literal'); None: the real speed."""
    relay: bool = True
    """Relay target estimates from neighbours (Section 2.2.2); false: own sensing only."""
    belief_timeout_ticks: Annotated[int, msgspec.Meta(ge=0)] | None = None
    """Forget an estimate this many ticks after it was sensed (None: never)."""


class PartitionSpec(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Splitting the network when a new target appears (Section 3.3); the scenario's [partition]."""

    method: Literal["none", "sggp", "sggp_wait", "sggp_connected", "rs"] = "none"
    """sggp: seed-growing graph partition by message passing (as written); sggp_wait: stragglers
    (components smaller than Theta_S) select nobody and join their nearest new neighbour's group
    when they connect; sggp_connected: sggp_wait, and the group grows only by agents whose leaving
    keeps the rest connected (agent/partition/reference.py, docs/claims.md C3.3); rs: random
    selection baseline."""
    rs_seed: int = 0
    """RS: the pre-shared seed every agent draws the same selection from."""


class AgentConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Everything one agent needs to run its node (the same file for every agent of a swarm)."""

    n_agents: Annotated[int, msgspec.Meta(ge=1, le=100000)]
    """Swarm size: agent ids are 0 .. n_agents-1."""
    dt_s: Pos
    """Time step [s]: tick k is t = k dt_s (schedules, belief ages, realtime partitions)."""
    dim: Literal[2, 3] = 2
    seed: int = 0
    """Run seed: the realtime radio-loss stream is agent_rng(seed, id, 'rt_loss')."""
    n_targets: Annotated[int, msgspec.Meta(ge=1)] = 1
    """Target indices a node accepts in its obs (0 .. n_targets-1)."""
    n_predators: Annotated[int, msgspec.Meta(ge=0)] = 0
    """Predator indices a node accepts in its obs (Chapter 5; 0: none)."""
    control: AgentControl = msgspec.field(default_factory=AgentControl)
    partition: PartitionSpec = msgspec.field(default_factory=PartitionSpec)
    learning: LearningParams = msgspec.field(default_factory=LearningParams)
    """Chapter 5: what a learning agent (law predator_avoidance) learns with."""
    sensing: MappingParams = msgspec.field(default_factory=MappingParams)
    """Chapter 6: measurement model, consensus filters, fusion, active-sensing bounds."""
    grid: Grid | None = None
    """Chapter 6: the map's grid (None: the law maps nothing)."""
    clock: Literal["lockstep", "realtime"] = "lockstep"
    comm_range_m: Pos | None = None
    """Communication range [m]; None: r = control.k * control.d_m."""
    cell_side_m: Pos | None = None
    """Side of the spatial cells of nbr/<cell>/... keys (None: comm_range_m). Must be the same
    for every agent of the swarm, or they do not hear each other."""
    listen_radius_m: Pos | None = None
    """Subscribe to every cell within this distance (None: comm_range_m * (1 + CELL_MARGIN))."""
    recovery_after_s: Pos = 1.0
    """Lockstep: ask a silent neighbour's history queryable after this long [s]."""
    round_deadline_s: Pos = 10.0
    """Lockstep: a neighbour still missing after recovery for this long is dropped [s]."""
    belief_every: Annotated[int, msgspec.Meta(ge=1)] = 10
    """Publish a belief (telemetry) every this many ticks."""
    stale_ticks: Annotated[int, msgspec.Meta(ge=0)] = 5
    """Realtime: neighbour states older than this many ticks are ignored."""
    radio: LinkLoss = msgspec.field(default_factory=LinkLoss)
    """Realtime: the loss and partitions the node applies to inbound neighbour messages (p(d)
    uses comm_range_m as the range); in lockstep the world applies them to the link set.
    Lockstep: the delay the node applies to neighbour states (``delay_ticks``, ``delay_jitter_ticks``)."""

    def __post_init__(self) -> None:
        self.control.check()
        if self.control.law == "potential_field" and self.dim != 2:
            raise ConfigError("dim: the potential_field law (2.6-2.11) is planar; use dim = 2")
        if self.partition.method.startswith("sggp") and self.clock == "realtime":
            raise ConfigError("partition.method: sggp runs its rounds in lockstep only (clock = 'lockstep')")
        if self.listen_radius_m is not None and self.listen_radius_m < self.comm_m:
            raise ConfigError(f"listen_radius_m: must be >= the comm range ({self.comm_m:g} m)")
        problem = (partition_problem(self.radio.partitions, self.n_agents, self.dim)
                   or delay_problem(self.radio, self.clock))
        if problem is not None:
            raise ConfigError(problem)
        if self.grid is not None and (problem := self.grid.problem()) is not None:
            raise ConfigError(f"grid.{problem}")
        laws = {self.control.law, *(ph.law for ph in self.control.schedule)}
        if laws & MAPPING_LAWS.keys() and self.grid is None:
            raise ConfigError(f"grid: law {self.control.law!r} builds a map and needs the map's grid")

    @property
    def comm_m(self) -> float:
        """The communication range in use [m]."""
        return self.comm_range_m if self.comm_range_m is not None else self.control.r_m


# --------------------------------------------------------------------------- runtime settings

def decide_config(cfg: AgentConfig) -> DecideConfig:
    """The control decision's configuration (shared verbatim with the batch engine)."""
    c = cfg.control
    return DecideConfig(law=c.law, params=c.params.resolved, dt_s=cfg.dt_s, lambda1=c.lambda1,
                        p_max_mps=c.p_max_mps, literal_target_speed_mps=c.literal_target_speed_mps,
                        velocity_command=c.velocity_command, schedule=tuple((ph.until_s, ph.law) for ph in c.schedule),
                        relay=c.relay, belief_timeout_ticks=c.belief_timeout_ticks, seed=cfg.seed,
                        n_agents=cfg.n_agents, learning=cfg.learning, extrapolate_states=c.extrapolate_states,
                        delay_ticks=cfg.radio.delay_ticks, delay_jitter_ticks=cfg.radio.delay_jitter_ticks,
                        mapping=cfg.sensing, grid=cfg.grid)


def message_loss(cfg: AgentConfig, agent_id: int) -> MessageLoss | None:
    """Realtime: the radio's loss and partitions, applied by the receiving node (None: none)."""
    if cfg.clock != "realtime":
        return None
    model = build_radio_model(cfg.comm_m, cfg.radio, cfg.seed)
    if model.ideal:
        return None
    return MessageLoss(model, agent_id, cfg.dt_s, agent_rng(cfg.seed, agent_id, "rt_loss"))


def node_settings(cfg: AgentConfig, run: str, agent_id: int) -> NodeSettings:
    """The runtime settings of node ``agent_id`` of run ``run``."""

    if not 0 <= agent_id < cfg.n_agents:
        raise ConfigError(f"agent id {agent_id} outside 0..{cfg.n_agents - 1} (n_agents = {cfg.n_agents})")
    comm = cfg.comm_m
    dcfg = decide_config(cfg)
    return NodeSettings(
        run=run, id=agent_id, n_agents=cfg.n_agents, dim=cfg.dim, decide=dcfg,
        needs_global_com=bool(set(dcfg.laws()) & NEEDS_GLOBAL_COM), n_targets=cfg.n_targets, n_predators=cfg.n_predators,
        cell_side_m=cfg.cell_side_m if cfg.cell_side_m is not None else comm,
        partition=PartitionConfig(cfg.partition.method, cfg.n_agents, cfg.partition.rs_seed),
        listen_radius_m=cfg.listen_radius_m if cfg.listen_radius_m is not None else comm * (1.0 + CELL_MARGIN),
        clock=cfg.clock, comm_range_m=comm,
        recovery_after_s=cfg.recovery_after_s, round_deadline_s=cfg.round_deadline_s,
        belief_every=cfg.belief_every, stale_ticks=cfg.stale_ticks, message_loss=message_loss(cfg, agent_id),
        config_hash=config_hash(cfg), config_fields=config_fields(cfg),
    )


# --------------------------------------------------------------------------- files

def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``a.b.c=value`` (value parsed as TOML, else taken as a string) in place."""
    if "=" not in assignment:
        raise ConfigError(f"--set {assignment!r}: expected key=value")
    key, raw = assignment.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    node: Any = data
    for depth, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            try:
                node = node[int(part)]
            except (ValueError, IndexError):
                raise ConfigError(f"{key}: no element {part!r}") from None
            continue
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, (dict, list)):
            raise ConfigError(f"{key}: {'.'.join(parts[: depth + 1])} is not a table")
        node = nxt
    last = parts[-1]
    if isinstance(node, list):
        try:
            node[int(last)] = _parse_value(raw)
        except (ValueError, IndexError):
            raise ConfigError(f"{key}: no element {last!r}") from None
    else:
        node[last] = _parse_value(raw)


def _msgspec_key(err: str) -> str:
    """Turn msgspec's '... - at `$.swarm.n`' into 'swarm.n: ...'."""
    if " - at `$" in err:
        msg, at = err.rsplit(" - at `$", 1)
        path = at.rstrip("`").lstrip(".")
        return f"{path}: {msg}" if path else msg
    return err


def _known_keys(typ: type, path: list[str]) -> list[str]:
    """The field names of the table at ``path`` (list indices skipped) in struct ``typ``; [] if unknown."""
    import msgspec.inspect as mi

    t: Any = mi.type_info(typ)
    for part in path:
        while isinstance(t, (mi.UnionType, mi.ListType)):
            t = next((u for u in t.types if not isinstance(u, mi.NoneType)), None) if isinstance(t, mi.UnionType) \
                else t.item_type
        if part.isdigit() or part.startswith("["):
            continue
        if not isinstance(t, mi.StructType):
            return []
        t = next((f.type for f in t.fields if f.name == part), None)
    while isinstance(t, (mi.UnionType, mi.ListType)):
        t = next((u for u in t.types if not isinstance(u, mi.NoneType)), None) if isinstance(t, mi.UnionType) \
            else t.item_type
    return [f.name for f in t.fields] if isinstance(t, mi.StructType) else []


def override_keys(overrides: list[str]) -> list[str]:
    """The keys of ``--set KEY=VALUE`` assignments, as typed."""
    return [o.split("=", 1)[0].strip() for o in overrides]


def unknown_key_message(key: str, known: list[str], typed: list[str] = ()) -> str:
    """'KEY: unknown key; did you mean X?', naming the key as typed (``--set a.bb.c``: 'a.bb.c', not 'a.bb')."""
    import difflib

    head, _, last = key.rpartition(".")
    full = next((t for t in typed if t == key or t.startswith(key + ".")), key)
    close = difflib.get_close_matches(last, known, n=1, cutoff=0.6)
    hint = f"; did you mean {head + '.' if head else ''}{close[0]}?" if close else ""
    where = "" if full == key else f" ({key} is not a key here)"
    return f"{full}: unknown key{where}{hint}"


def convert_strict(data: dict[str, Any], typ: type, typed: list[str] = ()) -> Any:
    """``msgspec.convert(data, typ, strict=True)``; errors become one-line ConfigErrors naming the key
    (the key as ``typed`` in a ``--set``, when one of them caused it) and the closest known key."""
    try:
        return msgspec.convert(data, typ, strict=True)
    except msgspec.ValidationError as exc:
        msg = str(exc)
        if msg.startswith("Object contains unknown field"):
            field_name = msg.split("`")[1]
            where = _msgspec_key(msg).split(":")[0]
            path = where if where.startswith("Object") else f"{where}.{field_name}"
            path = path.replace("Object contains unknown field `" + field_name + "`", field_name)
            parts = [p for p in path.replace("[", ".").replace("]", "").split(".") if p]
            raise ConfigError(unknown_key_message(path, _known_keys(typ, parts[:-1]), typed)) from None
        raise ConfigError(_msgspec_key(msg)) from None


def toml_with_overrides(text: str, overrides: list[str], source: str) -> dict[str, Any]:
    """TOML text as a dict after ``--set`` style overrides; ConfigError naming ``source`` or the key."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: invalid TOML: {exc}") from None
    for assignment in overrides:
        apply_override(data, assignment)
    apply_gain_preset(data)
    return data


def parse_agent_config(text: str, overrides: list[str] = (), source: str = "agent config") -> AgentConfig:
    """An AgentConfig from TOML text, after ``--set`` style overrides."""
    return convert_strict(toml_with_overrides(text, list(overrides), source), AgentConfig,
                          override_keys(overrides))


def load_agent_config(path: str | Path, overrides: list[str] = ()) -> AgentConfig:
    """An agent config file: TOML, or ``.msgpack`` (what the launcher writes)."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"--config {str(path)!r}: {exc.strerror or exc}") from None
    if path.suffix == ".msgpack":
        try:
            data = msgspec.msgpack.decode(raw)
        except msgspec.DecodeError as exc:
            raise ConfigError(f"{path}: not an agent config: {exc}") from None
        for assignment in overrides:
            apply_override(data, assignment)
        apply_gain_preset(data)
        return convert_strict(data, AgentConfig)
    return parse_agent_config(raw.decode(), overrides, str(path))


def _drop_none(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _drop_none(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, list):
        return [_drop_none(v) for v in obj]
    return obj


def dump_agent_config(cfg: AgentConfig, header: str = "") -> str:
    """TOML text of ``cfg`` (needs tomli_w). TOML has no null: an unset optional key (None:
    its derived default) is left out, which reads back as the same config."""
    import tomli_w

    data = _drop_none(msgspec.to_builtins(cfg))
    data["control"] = {"law": data["control"].pop("law"), **data["control"]}  # the law first: easier to read
    text = tomli_w.dumps(data)
    lines = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    return lines + ("\n" if lines else "") + text


def config_fields(cfg: AgentConfig) -> dict[str, str]:
    """Every resolved key of ``cfg`` as ``table.key`` -> its value as JSON: what a start-up
    handshake carries so that the other end can name the keys that differ, not just two hashes."""
    out: dict[str, str] = {}

    def walk(prefix: str, value: Any) -> None:
        if isinstance(value, dict) and value:
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            out[prefix] = msgspec.json.encode(value, order="sorted").decode()

    walk("", msgspec.to_builtins(cfg, order="sorted"))
    return out


def config_hash(cfg: AgentConfig) -> str:
    """A short hash of the resolved agent config (every key, defaults included, sorted): the world
    and each node compare it at the start-up handshake, so machines that run different scenarios
    or overrides stop with a clear error instead of a silently wrong run."""
    import hashlib

    return hashlib.sha256(msgspec.json.encode(cfg, order="sorted")).hexdigest()[:16]
