"""agent/ imports nothing from world/: a robot installs only the agent package.

Checked twice: statically (every import statement under agent/, including function-local
ones and importlib/__import__ calls with a literal module name), and at run time (a
subprocess in which importing world fails imports every agent module, then builds a node's
settings from an agent config alone).
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
AGENT = ROOT / "agent"


def _is_world(name: str | None) -> bool:
    return name is not None and (name == "world" or name.startswith("world."))


def world_imports(path: Path) -> list[str]:
    """'file:line: what' for every import of world in one source file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT)
    hits = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            hits += [f"{rel}:{node.lineno}: import {a.name}" for a in node.names if _is_world(a.name)]
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0 and _is_world(node.module):
                hits.append(f"{rel}:{node.lineno}: from {node.module} import ...")
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            arg = node.args[0]
            if name in ("import_module", "__import__") and isinstance(arg, ast.Constant) \
                    and isinstance(arg.value, str) and _is_world(arg.value):
                hits.append(f"{rel}:{node.lineno}: {name}({arg.value!r})")
    return hits


def test_the_static_scan_sees_every_kind_of_import(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    src = tmp_path / "m.py"
    src.write_text(textwrap.dedent("""
        import os, world.scenario
        def f():
            from world import batch
            import importlib
            importlib.import_module("world.radio")
            __import__("world")
        from worldly import x
    """))
    assert world_imports(src) == ["m.py:2: import world.scenario", "m.py:4: from world import ...",
                                  "m.py:6: import_module('world.radio')", "m.py:7: __import__('world')"]


def test_no_module_under_agent_imports_world():
    files = sorted(AGENT.rglob("*.py"))
    assert len(files) > 20
    hits = [h for f in files for h in world_imports(f)]
    assert not hits, "agent/ must not import world/:\n" + "\n".join(hits)


RUNTIME_CHECK = r'''
import importlib, importlib.abc, pkgutil, sys

class NoWorld(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "world" or name.startswith("world."):
            raise ImportError(f"blocked for this test: {name}")
        return None

sys.meta_path.insert(0, NoWorld())
import agent
names = [m.name for m in pkgutil.walk_packages(agent.__path__, "agent.")]
for name in names:
    importlib.import_module(name)
assert not [m for m in sys.modules if m == "world" or m.startswith("world.")]

from agent.config import parse_agent_config, node_settings
cfg = parse_agent_config("""
n_agents = 5
dt_s = 0.01
clock = "realtime"
[control]
law = "multi_com"
d_m = 6.0
[radio]
loss = 0.2
""")
ns = node_settings(cfg, "run", 4)
assert ns.id == 4 and ns.n_agents == 5 and ns.message_loss is not None and ns.decide.law == "multi_com"

from agent.cli import main
assert main(["--id", "0", "--scenario", "ch2_sine"]) == 2
print("imported", len(names))
'''


def test_agent_runs_without_world():
    out = subprocess.run([sys.executable, "-c", RUNTIME_CHECK], capture_output=True, text=True, timeout=120,
                         cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "imported" in out.stdout
    assert "--scenario needs the world package installed" in out.stderr
