"""``[[faults]]``: validated like every scenario key (one line naming the entry and key, exit 2),
fraction draws from the seed, and the launcher's process groups keep each fault's agents apart."""

from __future__ import annotations

import pytest

from world.cli.swarm import main
from world.engines.faults import fault_ids, process_groups
from world.scenario import ScenarioError, load_scenario

BASE = ["swarm.n=20", "sim.steps=100"]  # ch2_sine: dt = 0.002 s, the run ends at 0.2 s


def _load(*faults: str, extra=()):
    return load_scenario("ch2_sine", [*BASE, *extra, f"faults=[{', '.join(faults)}]"])


@pytest.mark.parametrize("fault, message", [
    ('{kind = "kill", at_s = 0.1}', "faults[0]: kind 'kill' needs exactly one of ids or fraction"),
    ('{kind = "kill", at_s = 0.1, ids = [1], fraction = 0.5}', "faults[0]: kind 'kill' needs exactly one of"),
    ('{kind = "kill", at_s = 0.1, ids = [20]}', "faults[0].ids: ids [20] outside 0..19 (swarm.n = 20)"),
    ('{kind = "kill", at_s = 0.5, ids = [1]}', "faults[0].at_s: 0.5 s is not before the run's end"),
    ('{kind = "kill", at_s = 0.1, fraction = 0.01}', "faults[0].fraction: 0.01 of 20 agents is none"),
    ('{kind = "freeze", at_s = 0.1, ids = [1]}', "faults[0].duration_s: kind 'freeze' needs a duration"),
    ('{kind = "kill", at_s = 0.1, ids = [1], duration_s = 1.0}', "faults[0].duration_s: kind 'kill' takes no"),
    ('{kind = "radio_cut", at_s = 0.1, duration_s = 0.05}', "faults[0].groups: give one or more disjoint"),
    ('{kind = "radio_cut", at_s = 0.1, duration_s = 0.05, groups = [[1, 2], [2]]}', "faults[0].groups: give"),
    ('{kind = "restart_router", at_s = 0.1, ids = [3]}', "faults[0].ids: kind 'restart_router' takes no ids"),
    ('{kind = "freeze", at_s = 0.1, ids = [1], duration_s = 1.0, signal = "TERM"}', "faults[0].signal: only"),
    ('{kind = "explode", at_s = 0.1}', "faults[0].kind: Invalid enum value 'explode'"),
    ('{kind = "kill", at_s = -1.0, ids = [1]}', "faults[0].at_s: Expected `float` >= 0"),
    ('{kind = "kill", at_s = 0.1, ids = [1], when = 3}', "faults[0].when: unknown key"),
])
def test_bad_faults_are_one_line_naming_the_key(fault, message):
    with pytest.raises(ScenarioError) as exc:
        _load(fault)
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_radio_cut_is_lockstep_only():
    with pytest.raises(ScenarioError, match=r"faults\[0\]\.kind: radio_cut edits the world's link sets: lockstep only"):
        _load('{kind = "radio_cut", at_s = 0.1, duration_s = 0.05, groups = [[1]]}', extra=["sim.clock='realtime'"])


def test_the_cli_exits_2_on_a_bad_fault_and_on_faults_without_processes(capsys, tmp_path):
    assert main(["run", "ch2_sine", *sum((["--set", o] for o in BASE), []), "--set",
                 'faults=[{kind = "kill", at_s = 0.1}]', "--out", str(tmp_path / "a"), "--quiet"]) == 2
    assert "swarm: error: faults[0]: kind 'kill' needs exactly one of ids or fraction" in capsys.readouterr().err
    assert main(["run", "ch2_sine", *sum((["--set", o] for o in BASE), []), "--set",
                 'faults=[{kind = "kill", at_s = 0.1, ids = [1]}]', "--out", str(tmp_path / "b"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "faults: [[faults]] act on agent processes; run with --engine processes (not batch)" in err
    assert not (tmp_path / "b" / "metrics.json").exists()


def test_fraction_is_drawn_from_the_seed_and_groups_keep_fault_agents_apart():
    sc = _load('{kind = "kill", at_s = 0.1, fraction = 0.25}', '{kind = "freeze", at_s = 0.1, duration_s = 0.05, '
               'ids = [0, 1, 2]}')
    ids = fault_ids(sc, 0)
    assert len(ids) == 5 and ids == fault_ids(sc, 0) and all(0 <= i < 20 for i in ids)
    other = load_scenario("ch2_sine", [*BASE, "seed=7", 'faults=[{kind = "kill", at_s = 0.1, fraction = 0.25}]'])
    assert fault_ids(other, 0) != ids  # another seed, another draw (fixed here: seeds 0 and 7)
    groups = process_groups(sc, 4)
    assert sorted(i for g in groups for i in g) == list(range(20))  # every agent once
    assert all(len(g) <= 4 for g in groups)
    for g in groups:  # a process holds kill agents only, freeze agents only, or neither
        kinds = {("kill" if i in ids else "freeze" if i in (0, 1, 2) else "none") for i in g}
        assert len(kinds) == 1, groups
    assert process_groups(load_scenario("ch2_sine", BASE), 4) == [list(range(a, a + 4)) for a in range(0, 20, 4)]
