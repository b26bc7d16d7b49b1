"""Make docs/images/dashboard.png: ch2_sine (Multi-CoM, 120 agents) in the served web viewer,
screenshotted by headless Chromium (bench/browser.py). Run: .venv/bin/python docs/screenshot.py"""

from pathlib import Path

import numpy as np

from world.engines.batch import run_batch
from bench.browser import capture
from world.viz.dashboard import AGENT_RGB, open_dashboard
from world.scenario import load_scenario

out = Path(__file__).parent / "images" / "dashboard.png"
sc = load_scenario("ch2_sine", ["sim.steps=2600"])  # t = 5.2 s: the flock is squeezing through the gap
dash = open_dashboard(sc, None, serve="web")
try:
    run_batch(sc, observers=[dash])
    dash.flush()
    ready = lambda img: int((np.abs(np.asarray(img).astype(int) - AGENT_RGB).max(-1) < 30).sum()) > 300
    print("rendered:", capture(dash.url, out, ready, timeout_s=120, settle_s=4.0), out)
finally:
    dash.close()
