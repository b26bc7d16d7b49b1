"""AgentConfig: what one agent needs, strict like a scenario, the same values as the scenario."""

import math

import msgspec
import pytest

from agent.config import (
    AgentConfig, ConfigError, decide_config, dump_agent_config, load_agent_config, node_settings,
    parse_agent_config,
)
from world.to_agent import decide_config as batch_decide_config
from world.scenario import load_scenario, scenario_names
from world.to_agent import agent_config

MINIMAL = """
n_agents = 4
dt_s = 0.01
[control]
law = "no_com"
d_m = 5.0
"""


def test_minimal_toml_fills_the_defaults():
    cfg = parse_agent_config(MINIMAL)
    assert cfg.control.d_m == 5.0 and cfg.control.k == 1.2 and cfg.control.c2_alpha is None
    assert cfg.comm_m == pytest.approx(6.0)  # r = k d
    ns = node_settings(cfg, "run", 3)
    assert ns.n_agents == 4 and ns.cell_side_m == cfg.comm_m and ns.listen_radius_m == cfg.comm_m * 1.25
    assert ns.decide.params.resolved.c2_alpha == 2.0 * math.sqrt(1500.0)
    assert ns.message_loss is None and ns.clock == "lockstep"
    assert msgspec.toml.decode(MINIMAL, type=AgentConfig) == cfg


@pytest.mark.parametrize("override, key", [
    ("control.k=1.0", "control.k"),
    ("control.kk=1", "control.kk: unknown key"),
    ("n_agents=0", "n_agents"),
    ("control.law=warp", "control.law: unknown law"),
    ("clock=never", "clock"),
    ("radio.loss=2", "radio.loss"),
    ("partition.method=sggp", None),
])
def test_errors_name_the_key(override, key):
    if key is None:
        parse_agent_config(MINIMAL, [override])  # lockstep sggp is fine
        with pytest.raises(ConfigError, match="^partition.method: sggp"):
            parse_agent_config(MINIMAL, [override, "clock=realtime"])
        return
    with pytest.raises(ConfigError, match=f"^{key}"):
        parse_agent_config(MINIMAL, [override])


def test_radio_partitions_are_checked_against_the_swarm():
    with pytest.raises(ConfigError, match=r"^radio.partitions\[0\].ids: ids must be in 0..3"):
        parse_agent_config(MINIMAL + "[[radio.partitions]]\nstart_s = 0.0\nend_s = 1.0\nids = [7]\n")


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_mapping_round_trips_and_matches_the_batch_engine(name, tmp_path):
    sc = load_scenario(name)
    cfg = agent_config(sc)
    assert decide_config(cfg) == batch_decide_config(sc)
    text = dump_agent_config(cfg, header=f"from {name}")
    assert text.startswith(f"# from {name}\n")
    assert "c2_alpha" not in text or sc.control.c2_alpha is not None  # unset stays unset
    (tmp_path / "agent.toml").write_text(text)
    assert load_agent_config(tmp_path / "agent.toml") == cfg
    (tmp_path / "agent.msgpack").write_bytes(msgspec.msgpack.encode(cfg))
    assert load_agent_config(tmp_path / "agent.msgpack") == cfg
    ns = node_settings(cfg, "r", sc.swarm.n - 1)
    assert ns.comm_range_m == sc.radio_range_m and ns.n_targets == max(1, len(sc.targets))


def test_realtime_loss_is_built_by_the_agent():
    sc = load_scenario("ch2_sine", ["sim.clock=realtime", "radio.loss=0.25", "radio.loss_exponent=2"])
    ml = node_settings(agent_config(sc), "r", 3).message_loss
    assert ml is not None and ml.model.loss == 0.25 and ml.model.range_m == sc.radio_range_m
    assert node_settings(agent_config(load_scenario("ch2_sine", ["radio.loss=0.25"])), "r", 3).message_loss is None


def test_overrides_apply_to_a_config_file(tmp_path):
    (tmp_path / "a.toml").write_text(MINIMAL)
    cfg = load_agent_config(tmp_path / "a.toml", ["control.c1_mt=6", "control.law=multi_com"])
    assert cfg.control.c1_mt == 6.0 and cfg.control.law == "multi_com"
    with pytest.raises(ConfigError, match="No such file"):
        load_agent_config(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="agent id 4 outside 0..3"):
        node_settings(cfg, "r", 4)


def test_swarm_agent_config_verb(tmp_path, capsys):
    from world.cli.swarm import main

    out = tmp_path / "agent.toml"
    assert main(["agent-config", "ch2_sine", "--set", "swarm.n=3", "--seed", "5", "--out", str(out)]) == 0
    cfg = load_agent_config(out)
    assert cfg == agent_config(load_scenario("ch2_sine", ["swarm.n=3"], seed=5))
    assert "--set swarm.n=3 --seed 5" in out.read_text().splitlines()[0]
    assert main(["agent-config", "ch2_sine", "--set", "swarm.nn=3"]) == 2
    assert "swarm.nn: unknown key" in capsys.readouterr().err
    assert main(["agent-config", "ch2_sine"]) == 0
    assert parse_agent_config(capsys.readouterr().out) == agent_config(load_scenario("ch2_sine"))


def test_config_hash_survives_the_toml_file_and_sees_an_override():
    from agent.config import config_hash, dump_agent_config, parse_agent_config
    from world.scenario import load_scenario
    from world.to_agent import agent_config

    cfg = agent_config(load_scenario("ch2_sine", ["swarm.n=5"]))
    assert config_hash(parse_agent_config(dump_agent_config(cfg))) == config_hash(cfg)
    other = agent_config(load_scenario("ch2_sine", ["swarm.n=5", "sim.dt_s=0.05"]))
    assert config_hash(other) != config_hash(cfg)
