"""Latency, reproducibly: a lockstep radio delay, its compensation, and gains for robots."""

import numpy as np
import pytest

from agent.config import ConfigError, parse_agent_config
from world.engines.batch import run_batch
from world.engines.launch import run_processes
from world.scenario import ScenarioError, load_scenario

pytestmark = pytest.mark.integration


def test_extrapolation_compensates_a_100_ms_delay_with_the_robot_gains():
    """robots_lab at 20 Hz with 2 ticks (100 ms) of delay: no collision either way; the
    compensation brings the late CoM error back to the undelayed one (measured 0.97 m without,
    0.41 m with, 0.42 m undelayed)."""
    runs = {name: run_batch(load_scenario("robots_lab", over)).recorder.summary() for name, over in {
        "with": [], "without": ["control.extrapolate_states=false"], "undelayed": ["radio.delay_ticks=0"]}.items()}
    assert all(s["collisions"] == 0 for s in runs.values())
    assert runs["with"]["com_error_mean_late"] < 0.6 * runs["without"]["com_error_mean_late"]
    assert runs["with"]["com_error_mean_late"] < 1.2 * runs["undelayed"]["com_error_mean_late"]


def test_robots_lab_is_identical_on_both_engines():
    sc = load_scenario("robots_lab", ["sim.steps=200"])
    assert np.abs(run_batch(sc).final_q - run_processes(sc, agents_per_process=5).final_q).max() == 0.0


def test_gain_presets_fill_only_what_is_not_given():
    sc = load_scenario("robots_lab", ["control.c1_mt=0.8"])
    assert (sc.control.c1_alpha, sc.control.c1_mt, sc.control.extrapolate_states) == (5.0, 0.8, True)
    assert load_scenario("ch2_sine").control.c1_alpha == 1500.0
    with pytest.raises(ScenarioError, match="control.gains: unknown preset 'fast'"):
        load_scenario("robots_lab", ["control.gains='fast'"])
    cfg = parse_agent_config('n_agents = 3\ndt_s = 0.05\n[control]\nlaw = "no_com"\ngains = "robot"\n')
    assert cfg.control.c1_alpha == 5.0 and cfg.control.extrapolate_states
    with pytest.raises(ConfigError, match="control.gains"):
        parse_agent_config('n_agents = 3\ndt_s = 0.05\n[control]\ngains = 3\n')
