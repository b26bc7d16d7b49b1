"""Containers on a real Docker engine: deploy/Dockerfile and deploy/docker-compose.yml bring up a
router, a world and 10 agent containers (`--scale agent=10`), the run completes and its
metrics.json matches the batch engine's; everything is torn down.

What it needs it installs (Debian's docker.io, docker-compose and debootstrap, with apt) and
starts (`dockerd --iptables=false --bridge=none`: no bridge network, containers use the host's
network on loopback). No registry is reachable here, so the base image is made locally by
deploy/base-image.sh (debootstrap + docker import, cached in /var/cache/swarmsense keyed by a hash
of its inputs). Skipped only when apt itself is missing or cannot install the packages."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import tomli_w

from tests.conftest import free_port

pytestmark = [pytest.mark.integration, pytest.mark.timeout(1800)]

REPO = Path(__file__).resolve().parents[2]
COMPOSE_FILE = REPO / "deploy" / "docker-compose.yml"
PACKAGES = {"dockerd": "docker.io", "docker-compose": "docker-compose", "debootstrap": "debootstrap"}
N = 10
STEPS = 80


def _sh(cmd: list[str], timeout: float = 600, env: dict | None = None, check: bool = True) -> subprocess.CompletedProcess:
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(cmd)} exited {out.returncode}:\n{out.stdout[-3000:]}\n{out.stderr[-3000:]}")
    return out


def _install() -> str:
    """Install what is missing; '' when ready, else why Docker cannot be installed here."""
    missing = [pkg for tool, pkg in PACKAGES.items() if shutil.which(tool) is None]
    if not missing:
        return ""
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        return f"Docker is missing ({', '.join(missing)}) and apt-get as root is not available to install it"
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", *missing]):
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=900, env=env)
        if out.returncode != 0:
            return f"apt-get could not install {', '.join(missing)}: {(out.stderr or out.stdout)[-500:]}"
    return ""


def _docker_cli() -> str:
    return "/usr/bin/docker" if os.path.exists("/usr/bin/docker") else shutil.which("docker")


@pytest.fixture(scope="module")
def docker():
    why = _install()
    if why:
        pytest.skip(why)
    cli = _docker_cli()
    started = None
    if subprocess.run([cli, "info"], capture_output=True, timeout=60).returncode != 0:
        log = open("/var/log/swarmsense-dockerd.log", "ab")
        started = subprocess.Popen(["dockerd", "--iptables=false", "--bridge=none"], stdout=log, stderr=log,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + 120
        while subprocess.run([cli, "info"], capture_output=True, timeout=60).returncode != 0:
            assert started.poll() is None, "dockerd exited; see /var/log/swarmsense-dockerd.log"
            assert time.monotonic() < deadline, "dockerd did not come up in 120 s"
            time.sleep(1)
    yield cli
    if started is not None:
        started.terminate()
        try:
            started.wait(timeout=60)
        except subprocess.TimeoutExpired:
            started.kill()


def _compose_cmd(cli: str) -> list[str]:
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    return [cli, "compose"]


def _scenario(path: Path) -> None:
    data = tomllib.loads((REPO / "world" / "scenarios" / "ch2_sine.toml").read_text())
    data["name"] = "compose_ci"
    data["sim"].update(steps=STEPS, record_every=10)
    data["swarm"].update(n=N, box_max_m=[16.0, 16.0])
    path.write_text(tomli_w.dumps(data))


def test_compose_router_world_and_10_agent_containers(docker, tmp_path):
    timings = {}
    t0 = time.monotonic()
    base = _sh(["sh", str(REPO / "deploy" / "base-image.sh")], timeout=900,
               env=dict(os.environ, DOCKER=docker)).stdout.strip().splitlines()[-1]
    timings["base_image_s"] = round(time.monotonic() - t0, 1)

    config, out = tmp_path / "config", tmp_path / "out"
    config.mkdir()
    out.mkdir()
    out.chmod(0o777)  # the containers run as uid 10001
    _scenario(config / "scenario.toml")
    _sh([sys.executable, "-m", "world.cli.swarm", "agent-config", str(config / "scenario.toml"), "--out",
         str(config / "agent.toml")], timeout=120)
    project = f"ssci{os.getpid()}"
    env = dict(os.environ, SWARM_RUN=f"ci{os.getpid()}", SWARM_PORT=str(free_port()), SWARM_CONFIG=str(config),
               SWARM_OUT=str(out), SWARM_IMAGE="swarmsense:ci", SWARM_BASE_IMAGE=base,
               COMPOSE_DOCKER_CLI_BUILD="0", DOCKER_BUILDKIT="0")
    compose = [*_compose_cmd(docker), "-f", str(COMPOSE_FILE), "-p", project]
    t0 = time.monotonic()
    _sh([*compose, "build", "router"], timeout=1200, env=env)
    timings["image_build_s"] = round(time.monotonic() - t0, 1)
    try:
        t0 = time.monotonic()
        _sh([*compose, "up", "-d", "--scale", f"agent={N}", "router", "world", "agent"], timeout=600, env=env)
        world_id = _sh([*compose, "ps", "-q", "world"], env=env).stdout.strip()
        assert world_id
        code = _sh([docker, "wait", world_id], timeout=600).stdout.strip()
        timings["run_s"] = round(time.monotonic() - t0, 1)
        logs = _sh([*compose, "logs", "--no-color", "world"], env=env, check=False).stdout
        assert code == "0", logs + _sh([*compose, "logs", "--no-color", "--tail", "20"], env=env, check=False).stdout
        agents = _sh([*compose, "ps", "-q", "agent"], env=env).stdout.split()
        assert len(agents) == N
        # every agent container ran one id of 0..N-1 and exited cleanly after the world's stop
        ids = []
        for c in agents:
            assert _sh([docker, "wait", c], timeout=120).stdout.strip() == "0"
            line = [ln for ln in _sh([docker, "logs", c]).stderr.splitlines() if ln.startswith("entrypoint:")]
            ids.append(int(line[0].split("--id ")[1].split()[0]))
        assert sorted(ids) == list(range(N))
    finally:
        t1 = time.monotonic()
        _sh([*compose, "down", "-v", "--remove-orphans", "--timeout", "5"], timeout=300, env=env, check=False)
        timings["teardown_s"] = round(time.monotonic() - t1, 1)
    left = _sh([docker, "ps", "-aq", "--filter", f"label=com.docker.compose.project={project}"]).stdout.split()
    assert left == []

    doc = json.loads((out / "metrics.json").read_text())
    assert doc["engine"] == "processes" and doc["agents"] == N and doc["steps"] == STEPS
    assert doc["stats_from_agents"] == N and doc["deadline_drops"] == 0 and doc["dropped"] == {}
    assert doc["messages"]["sent"]["state"] == N * STEPS and doc["messages"]["sent"]["cmd"] == N * STEPS
    # the containers' run is the batch engine's run of the same scenario
    from world.engines.batch import run_batch
    from world.runs.output import metrics_document
    from world.scenario import load_any_scenario

    ref = metrics_document(run_batch(load_any_scenario(str(config / "scenario.toml"))))
    assert json.dumps(doc["summary"], sort_keys=True) == json.dumps(ref["summary"], sort_keys=True)
    print(f"\ncompose: {timings}")
