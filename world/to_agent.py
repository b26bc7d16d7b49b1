"""Scenario -> AgentConfig: the part of a scenario one agent needs (agent/config.py).

The batch engine's control decision (world/engines/batch.py ``decide_config``), the launcher's
agent processes (world/engines/launch.py) and ``swarm agent-config`` all go through
``agent_config``, so every engine runs the agents with the same values. ``swarm-agent
--scenario`` finds ``agent_config_from_spec`` through the ``swarmsense.agent_config`` entry
point (pyproject.toml): agent/ never imports world/.
"""

from __future__ import annotations

import numpy as np

from agent.config import AgentConfig, AgentControl, LawConfig, PartitionSpec
from agent.config import decide_config as from_agent_config
from agent.control.decide import DecideConfig
from agent.core.radio import LinkLoss
from agent.mapping.params import Grid, MappingParams
from world.scenario import Scenario, load_any_scenario

__all__ = ["agent_config", "agent_config_from_spec"]


def agent_config(sc: Scenario) -> AgentConfig:
    """The AgentConfig every agent of scenario ``sc`` runs with (validated scenario expected)."""
    c = sc.control
    literal = None
    if c.law == "potential_field" and c.target_speed_mode == "literal":
        literal = float(np.linalg.norm(c.literal_target_velocity_mps))
    timeout = None
    if np.isfinite(sc.sensing.belief_timeout_s):
        timeout = int(round(sc.sensing.belief_timeout_s / sc.sim.dt_s))
    law = {name: getattr(c, name) for name in LawConfig.__struct_fields__}
    law["schedule"] = list(c.schedule)
    return AgentConfig(
        n_agents=sc.swarm.n, dt_s=sc.sim.dt_s, dim=sc.sim.dim, seed=sc.seed, n_targets=max(1, len(sc.targets)),
        n_predators=len(sc.predators),
        control=AgentControl(**law, literal_target_speed_mps=literal, relay=sc.sensing.relay,
                             belief_timeout_ticks=timeout),
        partition=PartitionSpec(method=sc.partition.method, rs_seed=sc.partition.rs_seed),
        learning=sc.learning,
        sensing=MappingParams(**{k: getattr(sc.sensing, k) for k in MappingParams.__struct_fields__}),
        grid=None if sc.field is None else Grid(min_m=tuple(sc.field.min_m), max_m=tuple(sc.field.max_m),
                                                cells=tuple(sc.field.cells)),
        clock=sc.sim.clock, comm_range_m=sc.radio.range_m if sc.radio.gate == "true" else sc.radio_range_m,  # None: r = k d
        recovery_after_s=sc.process.recovery_after_s, round_deadline_s=sc.process.round_deadline_s,
        belief_every=sc.sim.record_every,
        radio=LinkLoss(loss=sc.radio.loss, loss_exponent=sc.radio.loss_exponent, partitions=list(sc.radio.partitions),
                       delay_ticks=sc.radio.delay_ticks, delay_jitter_ticks=sc.radio.delay_jitter_ticks),
    )


def agent_config_from_spec(spec: str, overrides: list[str] = ()) -> AgentConfig:
    """``swarm-agent --scenario SPEC --set ...``: a scenario name, .toml or .msgpack path."""
    return agent_config(load_any_scenario(spec, list(overrides)))


def decide_config(sc: Scenario) -> DecideConfig:
    """The nodes' own DecideConfig (agent/config.py via ``agent_config``): one mapping for both engines."""
    return from_agent_config(agent_config(sc))
