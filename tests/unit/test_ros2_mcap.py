"""swarm run --mcap / swarm export --mcap: read back with mcap's reader and mcap-ros2-support's
decoder (not our code), the file holds the run: every recorded step, every agent, the metrics."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from world.cli.swarm import main

ARGS = ["ch2_sine", "--quiet", "--no-plots", "--set", "swarm.n=6", "--set", "sim.steps=50", "--set",
        "sim.record_every=5", "--set", "swarm.box_max_m=[20.0, 20.0]"]


def _read(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        profile = r.get_header().profile
        summary = r.get_summary()
        counts = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
        schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        msgs: dict[str, list] = {}
        for _schema, ch, m, dec in r.iter_decoded_messages():
            msgs.setdefault(ch.topic, []).append((m.log_time, dec))
    return profile, counts, schemas, msgs


def test_mcap_export_read_back_equals_the_run(tmp_path, capsys):
    from world.engines.batch import run_batch
    from world.scenario import load_scenario

    out = tmp_path / "run"
    assert main(["run", *ARGS, "--out", str(out), "--mcap", str(tmp_path / "a.mcap")]) == 0
    assert "swarm export:" in capsys.readouterr().out
    assert main(["export", str(out), "--mcap", str(tmp_path / "b.mcap")]) == 0
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()  # one writer, deterministic

    profile, counts, schemas, msgs = _read(tmp_path / "b.mcap")
    rows = list(csv.DictReader((out / "timeseries.csv").open()))
    k = len(rows)
    assert profile == "ros2"
    agent_topics = {f"/swarm/agent{i}/odom" for i in range(6)}
    assert set(counts) == {"/swarm/poses", "/swarm/markers", "/tf", "/diagnostics"} | agent_topics
    assert all(counts[t] == k for t in counts)  # one of each per recorded step (11: steps 0, 5, ..., 45 and the last)
    assert schemas["/swarm/poses"] == "geometry_msgs/msg/PoseArray" and schemas["/tf"] == "tf2_msgs/msg/TFMessage"

    sc = load_scenario("ch2_sine", [a for a in ARGS[4::2]])
    res = run_batch(sc)  # the same run again, in this process: the reference positions
    assert len(res.positions) == k
    for step, ((t_ns, pa), row, q) in enumerate(zip(msgs["/swarm/poses"], rows, res.positions)):
        assert t_ns == round(float(row["t"]) * 1e9)
        assert pa.header.stamp.sec * 10**9 + pa.header.stamp.nanosec == t_ns
        got = np.array([[p.position.x, p.position.y] for p in pa.poses])
        np.testing.assert_array_equal(got, q)
        # the timeseries' CoM error from the file's own poses and target marker
        markers = {(m.ns, m.id): m for m in msgs["/swarm/markers"][step][1].markers}
        tgt = markers["targets", 0].pose.position
        assert math.dist(got.mean(axis=0), (tgt.x, tgt.y)) == pytest.approx(float(row["com_error"]), rel=1e-12)
        diag = {kv.key: float(kv.value) for kv in msgs["/diagnostics"][step][1].status[0].values}
        assert diag["connectivity"] == pytest.approx(float(row["connectivity"]), rel=1e-8)
        assert diag["min_distance"] == pytest.approx(float(row["min_distance"]), rel=1e-8)
    t_last, od = msgs["/swarm/agent4/odom"][-1]
    np.testing.assert_array_equal([od.twist.twist.linear.x, od.twist.twist.linear.y], res.final_p[4])
    np.testing.assert_array_equal([od.pose.pose.position.x, od.pose.pose.position.y], res.final_q[4])
    tf = msgs["/tf"][0][1]
    assert [t.child_frame_id for t in tf.transforms] == [f"agent{i}" for i in range(6)]
    assert {t.header.frame_id for t in tf.transforms} == {"world"}


def test_mcap_export_of_a_folder_that_is_not_a_run_is_one_line_exit_2(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("swarm: error:") and "not a run folder" in err and "\n" not in err
    (tmp_path / "metrics.json").write_text('{"scenario": "ch2_sine"}')
    assert main(["export", str(tmp_path), "--mcap", str(tmp_path / "x.mcap")]) == 2
    assert "trajectory.npz: not found" in capsys.readouterr().err
