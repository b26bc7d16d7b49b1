"""The layer table of docs/architecture.md, enforced over every import statement of the product code.

Rules (each a test below, each also shown to fail on a planted violation):
- imports run only downward through the table ``LAYERS`` (a module may import its own room and any
  room below it, never a room above or a sibling on its own floor);
- no cycle between modules (function-local imports included);
- nothing imports world/cli/ (it only wires: parse, call one function, map exceptions to exit codes);
- no ``_private`` name is imported from another module;
- world/sim/ is pure: no Zenoh, subprocess, sockets, asyncio, matplotlib or Rerun;
- a function-local import is for a heavy optional library only, never for a project module;
- no folder holds more than 15 source files directly.

agent/ imports nothing from world/ is also checked at run time: a subprocess in which importing world
fails imports every agent module, then builds a node's settings from an agent config alone.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRODUCT = ("agent", "bridges", "world", "bench")

LAYERS: list[tuple[str, ...]] = [
    ("bench",),
    ("world.cli",),
    ("world.report",),
    ("world.runs",),
    ("world.engines",),
    ("world.viz", "world.emulators"),
    ("world.sim",),
    ("world.scenario", "world.to_agent", "world.words", "world.net"),
    ("bridges",),
    ("agent",),
]
"""Top floor first: the rooms of the house (docs/architecture.md, "Layers"). ``world.scenario``,
``world.to_agent``, ``world.words`` and ``world.net`` share the bottom floor of world/ and may import
each other (no cycle); the other rooms on one floor may not."""

SHARED_FLOOR = {("world.scenario", "world.to_agent", "world.words", "world.net")}
IMPURE = ("zenoh", "subprocess", "socket", "asyncio", "matplotlib", "rerun", "dask", "distributed")


def room(module: str, layers=LAYERS) -> tuple[int, str] | None:
    """(floor, room) of a module: the longest room name it starts with."""
    best = None
    for k, floor in enumerate(layers):
        for r in floor:
            if (module == r or module.startswith(r + ".")) and (best is None or len(r) > len(best[1])):
                best = (k, r)
    return best


def module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, root: Path) -> list[tuple[int, str, list[str], bool]]:
    """(line, imported module, names, function-local) for every import of a product module."""
    tree = ast.parse(path.read_text(), filename=str(path))
    top = {id(n) for n in tree.body}
    for n in tree.body:  # module-level if/try blocks count as top level
        if isinstance(n, (ast.If, ast.Try)):
            top |= {id(x) for x in ast.walk(n)}
    me = module_name(path, root)
    out = []
    for node in ast.walk(tree):
        local = id(node) not in top
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, [], local) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:
                base = me.split(".")[: len(me.split(".")) - node.level + (path.name == "__init__.py")]
                mod = ".".join(base + ([mod] if mod else []))
            out.append((node.lineno, mod, [a.name for a in node.names], local))
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
            arg = node.args[0]
            if name in ("import_module", "__import__") and isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                out.append((node.lineno, arg.value, [], True))
    return out


def sources(root: Path) -> list[Path]:
    return sorted(p for pkg in PRODUCT for p in (root / pkg).rglob("*.py") if (root / pkg).exists())


def graph(root: Path) -> dict[str, list[tuple[int, str, list[str], bool]]]:
    """module -> its imports of product modules (an ``from pkg import mod`` counted as pkg.mod)."""
    files = sources(root)
    known = {module_name(p, root) for p in files}
    out = {}
    for p in files:
        rows = []
        for line, mod, names, local in imports(p, root):
            if mod.split(".")[0] not in PRODUCT:
                continue
            subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in known]
            rows += [(line, s, [], local) for s in subs] or [(line, mod, names, local)]
        out[module_name(p, root)] = rows
    return out


def upward(root: Path, layers=LAYERS) -> list[str]:
    hits = []
    for me, rows in graph(root).items():
        a = room(me, layers)
        for line, mod, _names, _local in rows:
            b = room(mod, layers)
            if a is None or b is None or a[1] == b[1]:
                continue
            same_floor = a[0] == b[0] and any(a[1] in f and b[1] in f for f in SHARED_FLOOR)
            if b[0] < a[0] or (b[0] == a[0] and not same_floor):
                hits.append(f"{me}:{line}: imports {mod} ({b[1]} is not below {a[1]})")
    return hits


def cycles(root: Path) -> list[list[str]]:
    gr = graph(root)
    g = {m: sorted({mod for _, mod, _, _ in rows if mod in gr and mod != m}) for m, rows in gr.items()}
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in g.get(v, []):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10_000)
    for v in g:
        if v not in index:
            visit(v)
    return out


def private_names(root: Path) -> list[str]:
    return [f"{me}:{line}: imports {n} from {mod}" for me, rows in graph(root).items()
            for line, mod, names, _ in rows for n in names if n.startswith("_") and not n.startswith("__")]


def cli_importers(root: Path) -> list[str]:
    return [f"{me}:{line}: imports {mod}" for me, rows in graph(root).items() if not me.startswith("world.cli")
            for line, mod, _, _ in rows if mod == "world.cli" or mod.startswith("world.cli.")]


def local_imports(root: Path) -> list[str]:
    return [f"{me}:{line}: imports {mod} inside a function" for me, rows in graph(root).items()
            for line, mod, _, local in rows if local]


def impure_sim(root: Path) -> list[str]:
    hits = []
    for p in sources(root):
        me = module_name(p, root)
        if me == "world.sim" or me.startswith("world.sim."):
            hits += [f"{me}:{line}: imports {mod}" for line, mod, _, _ in imports(p, root)
                     if mod.split(".")[0] in IMPURE]
    return hits


def crowded(root: Path, limit: int = 15) -> list[str]:
    dirs = {p.parent for p in sources(root)}
    return [f"{d.relative_to(root)}: {n} source files" for d in sorted(dirs)
            if (n := len(list(d.glob("*.py")))) > limit]


# ------------------------------------------------------------------ the house as it is

def test_imports_only_run_downward():
    assert len(sources(ROOT)) > 100
    hits = upward(ROOT)
    assert not hits, "imports that run up the layer table (docs/architecture.md):\n" + "\n".join(hits)


def test_no_cycle_between_modules():
    assert not cycles(ROOT), cycles(ROOT)


def test_no_private_name_is_imported_from_another_module():
    hits = private_names(ROOT)
    assert not hits, "\n".join(hits)


def test_nothing_imports_the_cli():
    hits = cli_importers(ROOT)
    assert not hits, "\n".join(hits)


def test_project_modules_are_imported_at_the_top():
    hits = local_imports(ROOT)
    assert not hits, "function-local imports of project modules (hoist them; a cycle is a design error):\n" + \
        "\n".join(hits)


def test_sim_is_pure():
    hits = impure_sim(ROOT)
    assert not hits, "\n".join(hits)


def test_no_folder_is_crowded():
    assert not crowded(ROOT), crowded(ROOT)


def test_the_docs_table_names_every_room():
    arch = (ROOT / "docs" / "architecture.md").read_text()
    for floor in LAYERS:
        for r in floor:
            assert f"`{r.replace('.', '/')}" in arch, f"docs/architecture.md does not name {r}"


# ------------------------------------------------------------------ each rule fails on a planted violation

def _plant(tmp_path: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    for pkg in PRODUCT:
        (tmp_path / pkg).mkdir(exist_ok=True)
    return tmp_path


def test_a_planted_upward_import_is_reported(tmp_path):
    root = _plant(tmp_path, {
        "world/__init__.py": "", "world/sim/__init__.py": "", "world/engines/__init__.py": "",
        "world/engines/batch.py": "X = 1\n",
        "world/sim/physics.py": "from world.engines.batch import X\n",      # sim -> engines: up
        "agent/__init__.py": "", "agent/node.py": "import world.sim.physics\n",  # agent -> world: up
        "world/viz/__init__.py": "", "world/viz/plots.py": "from world.emulators import mavsim\n",  # a sibling
        "world/emulators/__init__.py": "", "world/emulators/mavsim.py": "",
        "world/engines/launch.py": "from world.sim.physics import X\n",   # down: fine
    })
    hits = upward(root)
    assert any(h.startswith("world.sim.physics:1: imports world.engines.batch") for h in hits), hits
    assert any(h.startswith("agent.node:1: imports world.sim.physics") for h in hits), hits
    assert any(h.startswith("world.viz.plots:1: imports world.emulators.mavsim") for h in hits), hits
    assert not any(h.startswith("world.engines.launch") for h in hits), hits


def test_planted_cycles_private_names_cli_imports_local_imports_and_impurity_are_reported(tmp_path):
    root = _plant(tmp_path, {
        "world/__init__.py": "", "world/runs/__init__.py": "", "world/cli/__init__.py": "",
        "world/runs/a.py": "from world.runs.b import _helper\n",
        "world/runs/b.py": "def _helper(): pass\ndef f():\n    from world.runs import a\n",
        "world/runs/c.py": "from world.cli.swarm import main\n",
        "world/cli/swarm.py": "def main(): pass\n",
        "world/sim/__init__.py": "", "world/sim/noise.py": "import zenoh\n",
    })
    assert cycles(root) == [["world.runs.a", "world.runs.b"]]
    assert private_names(root) == ["world.runs.a:1: imports _helper from world.runs.b"]
    assert cli_importers(root) == ["world.runs.c:1: imports world.cli.swarm"]
    assert local_imports(root) == ["world.runs.b:3: imports world.runs.a inside a function"]
    assert impure_sim(root) == ["world.sim.noise:1: imports zenoh"]


def test_the_scan_sees_every_kind_of_import(tmp_path):
    src = tmp_path / "agent" / "m.py"
    src.parent.mkdir()
    src.write_text(textwrap.dedent("""
        import os, world.scenario
        def f():
            from world import engines
            import importlib
            importlib.import_module("world.sim.radio")
        from . import tick
    """))
    got = sorted((line, mod, local) for line, mod, _names, local in imports(src, tmp_path))
    assert got == [(2, "os", False), (2, "world.scenario", False), (4, "world", True),
                   (5, "importlib", True), (6, "world.sim.radio", True), (7, "agent", False)]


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
