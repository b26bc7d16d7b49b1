"""The README's list of `swarm-bridge` kinds is the command table's (bridges/cli.py KINDS + mocap)."""

from __future__ import annotations

import re
from pathlib import Path

from bridges.cli import KINDS

ROOT = Path(__file__).resolve().parents[2]


def test_readme_lists_every_bridge_kind():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"`swarm-bridge` \(([^)]*)\)", text)
    assert m is not None, "README: the `swarm-bridge` (...) list is gone"
    listed = set(re.findall(r"`([a-z0-9]+)`", m.group(1)))
    assert listed == set(KINDS) | {"mocap"}


def test_robots_doc_has_a_section_per_vehicle_bridge():
    text = (ROOT / "docs" / "robots.md").read_text()
    for kind in ("mavlink", "crazyflie"):
        assert f"swarm-bridge {kind}" in text
    assert "## Crazyflies" in text and "### Not tried on real hardware" in text
