"""How far the served web viewer trails a run: `python -m bench.dashboard_lag [--every-frame]`.

A paced batch run (ch2_circle, 12 agents, one recorded frame per 1/FPS s, as a processes run
at ~85 steps/s gives) streams into the web viewer (`swarm run --dashboard`), opened in headless
Chromium (software WebGL). With every scene the viewer gets, a clock marker is drawn: a thick
line whose colour encodes the frame's index. Each screenshot is decoded to the frame the viewer
shows; its lag is the wall time since that frame was produced. `--every-frame` feeds the viewer
every frame and every metrics row at once (the feed before LiveFeed) for a side-by-side ratio.
Prints the calls per frame and the lag; numbers depend on the load of the machine.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np
import rerun as rr
from world.engines.batch import run_batch
from bench.browser import capture, chromium_path
from world.viz.dashboard import LIVE_HZ, open_dashboard
from world.scenario import load_scenario

MARK = 250
"""The clock marker's blue channel; red and green hold the frame index (base 15, 16 levels apart)."""


def colour(f: int) -> list[int]:
    return [16 * (f % 15) + 8, 16 * ((f // 15) % 15) + 8, MARK]


def decode(img) -> int | None:
    """The frame index (mod 225) of the clock marker in a screenshot, or None if it is not drawn."""
    a = np.asarray(img).astype(int)
    m = ((a[..., 2] == MARK) & (a[..., 0] <= 232) & (a[..., 1] <= 232)
         & ((a[..., 0] - 8) % 16 == 0) & ((a[..., 1] - 8) % 16 == 0))
    if m.sum() < 50:
        return None
    codes = ((a[..., 0][m] - 8) // 16) + 15 * ((a[..., 1][m] - 8) // 16)
    return int(np.bincount(codes).argmax())


def main(argv: list[str] | None = None) -> int:

    ap = argparse.ArgumentParser(prog="python -m bench.dashboard_lag")
    ap.add_argument("--fps", type=float, default=8.5, help="recorded frames per second of the run (default 8.5)")
    ap.add_argument("--seconds", type=float, default=30.0, help="length of the run at that pace")
    ap.add_argument("--hz", type=float, default=LIVE_HZ, help="scene frames per second sent to the viewer")
    ap.add_argument("--every-frame", action="store_true", help="send every frame and row at once (the old feed)")
    ap.add_argument("--size", default="1280x800", help="browser window WxH (the rasterizer's work)")
    ap.add_argument("--out", type=Path, default=Path("bench/results"))
    args = ap.parse_args(argv)
    if chromium_path() is None:
        print("bench.dashboard_lag: needs chromium")
        return 2
    sc = load_scenario("ch2_circle", ["swarm.n=12", f"sim.steps={int(args.seconds * args.fps * 10)}"])
    args.out.mkdir(parents=True, exist_ok=True)
    dash = open_dashboard(sc, args.out / "dashboard_lag.rrd", serve="web", live_hz=1e9 if args.every_frame else args.hz)
    if args.every_frame:
        dash.live.metrics_every_s = 0.0
    made: list[float] = []
    lg = dash.live.logger
    scene = lg.log_scene

    def with_clock(frame) -> None:
        scene(frame)
        c = np.asarray(frame.q).mean(axis=0)[:2] + [0.0, 60.0]
        lg.rec.log("swarm/clock", rr.LineStrips2D([[c, c + [30.0, 0.0]]], colors=[colour(len(made) - 1)],
                                                  radii=rr.Radius.ui_points(12.0)))

    lg.log_scene = with_clock

    def pace(_frame) -> None:
        made.append(time.perf_counter())
        time.sleep(max(0.0, 1.0 / args.fps - 0.003))

    runner = threading.Thread(target=run_batch, args=(sc,), kwargs={"observers": [pace, dash]})
    t0 = time.perf_counter()
    runner.start()
    samples: list[tuple[float, int, int, float]] = []

    def ready(img) -> bool:
        now, shown, n = time.perf_counter(), decode(img), len(made)
        if shown is not None and n:
            cand = [c for c in range(shown, n + 225, 225) if c < n] or [shown]
            samples.append((round(now - t0, 1), n, cand[-1], round(now - made[min(cand[-1], n - 1)], 2)))
        return not runner.is_alive()

    capture(dash.url, args.out / "dashboard_lag.png", ready, timeout_s=args.seconds * 3 + 90, every_s=1.0, settle_s=0.5,
            size=tuple(int(x) for x in args.size.split("x")))
    runner.join()
    dash.close()
    wall = made[-1] - made[0]
    late = [s for s in samples if s[0] > 15] or samples
    doc = {"every_frame": args.every_frame, "size": args.size, "hz": None if args.every_frame else args.hz, "frames": len(made),
           "frames_per_s": round(len(made) / wall, 2), "scenes_sent": dash.live.sent,
           "live_calls_per_frame": round(lg.calls / dash.live.offered, 2),
           "file_calls_per_frame": round(dash.logger.calls / dash.logger.frames, 2),
           "lag_s_median": float(np.median([s[3] for s in late])) if late else None,
           "lag_s_max": max(s[3] for s in late) if late else None,
           "viewer_frames_per_s": round((late[-1][2] - late[0][2]) / (late[-1][0] - late[0][0]), 2)
           if len(late) >= 2 and late[-1][0] > late[0][0] else None,
           "samples": samples}
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
