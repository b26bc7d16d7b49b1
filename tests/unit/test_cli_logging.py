"""`swarm` prints the world's warnings (an agent lost, a fault fired) as one ``swarm:`` line each."""

from __future__ import annotations

import subprocess
import sys

CODE = """
import logging
from world.cli.swarm import _log_to_stderr
_log_to_stderr()
_log_to_stderr()  # idempotent: one line per record, not two
logging.getLogger("swarm.world").warning("agent 3 lost at tick 7")
logging.getLogger("swarm.faults").info("not shown: below WARNING")
logging.getLogger("distributed").warning("a library's own warning")
"""


def test_world_warnings_get_the_swarm_prefix_and_library_warnings_do_not():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=60, check=True)
    lines = out.stderr.splitlines()
    assert lines == ["swarm: agent 3 lost at tick 7", "a library's own warning"], out.stderr
