"""NodeSettings from a scenario (what an agent needs to know to run its part)."""

from __future__ import annotations

from agent.control.registry import NEEDS_GLOBAL_COM
from agent.node import NodeSettings
from agent.partition.runtime import PartitionConfig

__all__ = ["node_settings", "CELL_MARGIN"]

CELL_MARGIN = 0.25
"""Listen radius = comm range * (1 + CELL_MARGIN): subscriptions run ahead of motion."""


def node_settings(sc, run: str, agent_id: int) -> NodeSettings:
    from world.batch import decide_config  # scenario -> DecideConfig, shared with the batch engine

    comm = sc.radio_range_m
    cfg = decide_config(sc)
    return NodeSettings(
        run=run, id=agent_id, n_agents=sc.swarm.n, dim=sc.sim.dim, decide=cfg,
        needs_global_com=bool(set(cfg.laws()) & NEEDS_GLOBAL_COM), n_targets=max(1, len(sc.targets)),
        cell_side_m=comm,
        partition=PartitionConfig(sc.partition.method, sc.swarm.n, sc.partition.rs_seed),
        listen_radius_m=comm * (1.0 + CELL_MARGIN), clock=sc.sim.clock, comm_range_m=comm,
        recovery_after_s=sc.process.recovery_after_s, round_deadline_s=sc.process.round_deadline_s,
        belief_every=sc.sim.record_every, message_loss=_message_loss(sc, agent_id),
    )


def _message_loss(sc, agent_id: int):
    """Realtime: the radio's loss and partitions, applied by the receiving node."""
    from agent.core.radio import MessageLoss
    from agent.core.rng import agent_rng
    from world.radio import radio_model

    model = radio_model(sc)
    if sc.sim.clock != "realtime" or model.ideal:
        return None
    return MessageLoss(model, agent_id, sc.sim.dt_s, agent_rng(sc.seed, agent_id, "rt_loss"))
