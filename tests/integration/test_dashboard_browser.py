"""The served Rerun web viewer, opened in headless Chromium while a small swarm runs, draws the swarm.

Pixels, not HTTP: the screenshot must hold enough pixels of the agents' colour (AGENT_RGB),
which neither the loading screen nor an error page has. Everything stays on 127.0.0.1.
"""

import shutil
import subprocess
import threading
import time

import numpy as np
import pytest

from world.engines.batch import run_batch
from bench.browser import capture, chromium_path
from world.viz.dashboard import AGENT_RGB, open_dashboard
from world.scenario import load_scenario


def _chromium() -> str | None:
    if chromium_path() is None and shutil.which("apt-get"):  # CI installs it (.ci/run); try once here too
        subprocess.run(["bash", "-c", "apt-get update -qq && apt-get install -y -qq chromium"],
                       capture_output=True, timeout=600)
    return chromium_path()


def agent_pixels(img) -> int:
    a = np.asarray(img).astype(int)
    return int((np.abs(a - np.array(AGENT_RGB)).max(axis=-1) < 30).sum())


@pytest.mark.integration
def test_headless_chromium_sees_the_swarm_in_the_served_viewer(tmp_path):
    if _chromium() is None:
        pytest.skip("chromium is not installed and could not be installed (apt-get failed)")
    sc = load_scenario("ch2_sine", ["swarm.n=40", "sim.steps=3000"])
    dash = open_dashboard(sc, tmp_path / "recording.rrd", serve="web")
    try:
        url = dash.url
        assert url.startswith("http://127.0.0.1:")
        # both of the viewer's servers listen on loopback only
        ss = subprocess.run(["ss", "-ltnH"], capture_output=True, text=True).stdout if shutil.which("ss") else ""
        for port in (dash.viewer.grpc_port, dash.viewer.web_port):
            lines = [ln for ln in ss.splitlines() if f":{port} " in ln]
            assert all("127.0.0.1:" in ln for ln in lines), lines
        # the batch engine is fast: pace it (outside the engine, in an observer) so the viewer
        # loads while the swarm still moves (~300 frames x 40 ms)
        runner = threading.Thread(target=run_batch, args=(sc,), kwargs={"observers": [dash, lambda _f: time.sleep(0.04)]})
        t0 = time.perf_counter()
        runner.start()  # the browser loads while the swarm runs
        seen, running = [], []

        def ready(img) -> bool:
            seen.append(agent_pixels(img))
            running.append(runner.is_alive())
            return seen[-1] > 100

        ok = capture(url, tmp_path / "viewer.png", ready, timeout_s=120)
        runner.join(timeout=120)
        print(f"viewer rendered the swarm after {time.perf_counter() - t0:.1f} s; agent pixels {seen}, run still going: {running[-1:]}")
        assert ok, f"no swarm in the screenshot ({tmp_path / 'viewer.png'}); agent pixels per try: {seen}"
    finally:
        dash.close()
