"""The reproduction report's parts: provenance, run matching, verdicts over seeds, the quoted claims,
the README table, and the options the verdicts compare (radio gate, exact velocity command, D_tt readings,
forgetting a vanished target)."""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from world.report.registry import CLAIMS
from world.report.claims import Claim, RunSpec, Verdict
from world.cli.swarm import main
from world.report.build import Outcome, update_readme
from world.report.claims import FULL_SEEDS, spec_seeds
from world.scenario import ScenarioError, load_scenario


def test_metrics_json_records_provenance_with_the_overrides_as_typed(tmp_path):
    from world.runs.provenance import scenario_hash

    out = tmp_path / "r"
    assert main(["run", "ch2_single_sensor", "--set", "sim.steps=20", "--seed", "4", "--quiet", "--no-plots",
                 "--out", str(out)]) == 0
    prov = json.loads((out / "metrics.json").read_text())["provenance"]
    assert prov["overrides"] == ["sim.steps=20"]
    assert prov["seed"] == 4 and prov["engine"] == "batch" and prov["scenario"] == "ch2_single_sensor"
    assert prov["config_hash"] == scenario_hash(load_scenario("ch2_single_sensor", ["sim.steps=20"], seed=4))
    assert prov["config_hash"] != scenario_hash(load_scenario("ch2_single_sensor", [], seed=4))
    assert prov["version"] and (prov["commit"] is None or re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", prov["commit"]))


def test_report_refuses_a_run_whose_scenario_differs_from_the_claims(tmp_path):
    """The issue's case: a shrunk ch2_free_space is not judged as C2.3's run."""
    runs = tmp_path / "runs"
    assert main(["run", "ch2_free_space", "--set", "swarm.n=5", "--set", "sim.steps=200", "--quiet", "--no-plots",
                 "--out", str(runs / "small")]) == 0
    assert main(["report", str(runs), "--out", str(tmp_path / "rep")]) == 0
    report = (tmp_path / "rep" / "report.md").read_text()
    assert "| C2.3 |" not in report
    row = next(line for line in report.splitlines() if line.startswith("| ") and "ch2_free_space" in line)
    assert "refused: its scenario differs" in row and "swarm.n=5 sim.steps=200" in row
    assert "1 run(s) refused" in report


def test_report_on_a_missing_folder_fails_with_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nonexistent")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no such folder" in err[0]
    (tmp_path / "empty").mkdir()
    assert main(["report", str(tmp_path / "empty")]) == 2
    assert main(["report", "--reproduce", "--seeds", "0"]) == 2


def _claim(**kw) -> Claim:
    return Claim("CX.1", "text", (RunSpec("ch2_sine", "no_com"),), lambda runs, figdir: None, **kw)


def test_three_verdicts_over_seeds_with_k_of_n_mean_and_spread():
    good = Verdict("a", True, parts={"p": True, "q": True}, numbers={"err": 1.0})
    half = Verdict("b", False, parts={"p": True, "q": False}, numbers={"err": 3.0})
    none = Verdict("c", False, parts={"p": False, "q": False}, numbers={"err": 5.0})
    o = Outcome(_claim(), [(1, good), (2, half), (3, none)])
    assert (o.k, o.n, o.status) == (1, 3, "partly")
    assert o.numbers()["err"] == (3.0, 1.0, 5.0, 3)
    assert o.ours() == "err 3 (1-5)"
    assert o.reason() == "holds in 1 of 3 seeds (1, 2, 3); fails: p 2 of 3, q 1 of 3"
    assert Outcome(_claim(), [(1, good), (2, good), (3, good)]).status == "holds"
    assert Outcome(_claim(), [(1, none), (2, none)]).status == "does not hold"
    # a part only we add ("ours: ...") is reported, never judged
    ours = Verdict("d", True, parts={"p": True, "ours: ratio filter": False})
    assert Outcome(_claim(per_seed=False), [(None, ours)]).judged == "holds"


def test_seeds_start_with_the_scenarios_own_and_are_recorded():
    spec = RunSpec("ch3_mia", "mia")
    assert spec_seeds(spec, 5) == [3, 1, 2, 4, 5]
    assert spec_seeds(RunSpec("ch2_single_sensor", "potential_field", seeded=False), 5) == [None]
    assert spec_seeds(RunSpec("ch6_cf_test", "mapping_multi_com", ("seed=2",)), 5) == [None]


def test_every_claim_quotes_the_briefs_text_and_docs_claims_md_says_the_same():
    from world.report.text import CLAIM_TEXT

    docs = re.sub(r"\s+", " ", (Path(__file__).parents[2] / "docs" / "claims.md").read_text())
    assert {c.quoted for c in CLAIMS.values()} <= set(CLAIM_TEXT)
    for cid, text in CLAIM_TEXT.items():
        assert f"{cid} {text}" in docs, cid
    assert all(c.theirs for c in CLAIMS.values())
    for c in CLAIMS.values():   # every corrected variant sits beside a claim and docs/claims.md says why
        if c.variant_of:
            assert c.variant_of in CLAIMS and not CLAIMS[c.variant_of].variant_of and c.variant and c.why
            assert f"`{c.variant}`" in docs and c.id in docs, c.id


def test_readme_table_is_replaced_between_its_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- claims-table:start -->\nold\n<!-- claims-table:end -->\nrest\n")
    update_readme(readme, "| new |\n")
    assert readme.read_text() == "intro\n<!-- claims-table:start -->\n| new |\n<!-- claims-table:end -->\nrest\n"
    (tmp_path / "bare.md").write_text("no markers\n")
    with pytest.raises(ScenarioError):
        update_readme(tmp_path / "bare.md", "x")


def test_the_readme_table_is_the_reports():
    """README.md's claims table is generated (swarm report ... --readme-table README.md)."""
    text = (Path(__file__).parents[2] / "README.md").read_text()
    table = text.split("<!-- claims-table:start -->")[1].split("<!-- claims-table:end -->")[0]
    head, rest = table.strip().split("\n", 1)
    # which report: the full one, at the seed policy's full count (not the quick report, not an older one)
    assert head.startswith("_Generated ") and f"from the full report (`--reproduce`, up to {FULL_SEEDS} seeds" in head
    assert rest.strip().startswith("| claim | dissertation | ours | verdict | reason |")
    ids = re.findall(r"^\| (C\d\.\d) \|", table.split("| claim | as written |")[0], re.M)
    assert ids == [c for c in CLAIMS if not CLAIMS[c].variant_of]  # every claim as written, in the registry's order


def test_estimated_radio_gate_widens_the_radio_only_when_asked():
    sc = load_scenario("ch4_sine")
    assert sc.radio_range_m == sc.r_m
    est = load_scenario("ch4_sine", ["radio.gate='estimated'"])
    assert est.radio_range_m == pytest.approx(est.r_m + 6.0 * math.sqrt(2.0) * 1.0)
    with pytest.raises(ScenarioError, match="radio.gate"):
        load_scenario("ch4_sine", ["radio.gate='estimated'", "radio.range_m=30.0"])


def test_exact_velocity_command_moves_the_sensor_by_p_r_dt():
    from agent.control.potential_field import potential_field_accel, potential_field_velocity
    from world.sim.physics import integrate

    q, p = np.array([[0.0, 0.0]]), np.array([[3.0, -1.0]])
    qt, pt, known = np.array([[50.0, 20.0]]), np.array([[5.0, 5.0]]), np.array([True])
    p_r = potential_field_velocity(q, qt, pt, 9.0, 77.8)
    dt = 0.1
    q_lit, _ = integrate(q, p, potential_field_accel(q, p, qt, pt, known, 9.0, 77.8, dt), dt)
    q_ex, _ = integrate(q, p, potential_field_accel(q, p, qt, pt, known, 9.0, 77.8, dt, exact=True), dt)
    np.testing.assert_allclose(q_ex, q + p_r * dt, rtol=0, atol=1e-12)
    np.testing.assert_allclose(q_lit, q + 0.5 * (p + p_r) * dt, rtol=0, atol=1e-12)  # half a step late


def test_d_tt_is_reported_four_ways():
    from world.sim.groups import group_summary

    # 2 agents, one group, moving 1 m per step in x towards a target at x = 10 (tracked within 3 m)
    t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    pos = [np.array([[k, 0.0], [k, 2.0]], dtype=float) for k in range(9)]
    targets = [[[10.0, 1.0]] for _ in t]
    groups = [np.zeros(2, dtype=int) for _ in t]
    (g,) = group_summary(t, pos, targets, groups, 9.0, 3.0, 1e9, 0)
    assert g["tracking_time_s"] == 7.0                # CoM at x = 7 is 3 m from the target
    assert g["travel_distance"] == pytest.approx(14.0)  # summed over the 2 members
    assert g["travel_distance_mean"] == pytest.approx(7.0)
    assert g["travel_distance_com"] == pytest.approx(7.0)
    assert g["target_distance_sum"] == pytest.approx(2 * math.hypot(10.0, 1.0))


def test_a_vanished_rendezvous_point_is_forgotten_the_tick_it_goes():
    """ch3_mia: the rendezvous point disappears at 3 s; one tick later no uninformed agent still
    steers at it (belief_timeout_s = 0; the former 0.01 s kept it 5 ticks)."""
    from world.engines.batch import run_batch

    sc = load_scenario("ch3_mia", ["sim.steps=1502", "sim.record_every=500"])
    res = run_batch(sc)
    informed = set(res.extra["informed"])
    known = res.rows.beliefs.known
    assert not any(known[i] for i in range(sc.swarm.n) if i not in informed)
    old = run_batch(load_scenario("ch3_mia", ["sim.steps=1502", "sim.record_every=500",
                                              "sensing.belief_timeout_s=0.01"]))
    assert sum(old.rows.beliefs.known) > len(informed)  # the stale belief the fix removes
    with pytest.raises(ScenarioError, match="belief_timeout_s"):
        load_scenario("ch3_mia", ["sensing.belief_timeout_s=-1.0"])
