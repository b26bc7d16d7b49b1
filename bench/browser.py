"""Screenshots of a page in headless Chromium, driven over the DevTools protocol (stdlib only).

Rerun's web viewer draws its first frame seconds after the page loads (it downloads and
compiles its wasm, then streams the recording), so ``chromium --screenshot`` catches only the
loading screen. Here Chromium runs with ``--remote-debugging-pipe`` (the protocol over file
descriptors 3 and 4, no debugging port is opened) and we take screenshots until ``ready``
accepts one or the time is up.

Chromium is confined to loopback: ``--host-resolver-rules`` resolves every host name but
127.0.0.1 to nothing, and background networking, component updates and sync are off.
"""

from __future__ import annotations

import base64
import fcntl
import io
import json
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Callable

from world.words import seconds

__all__ = ["chromium_path", "capture", "BrowserError", "CHROMIUM_FLAGS"]

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--disable-default-apps", "--disable-extensions", "--mute-audio",
    "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1",
]


class BrowserError(RuntimeError):
    pass


def chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


class _Pipe:
    """The DevTools protocol over Chromium's pipe: NUL-terminated JSON messages."""

    def __init__(self, to_chrome: int, from_chrome: int) -> None:
        self._w, self._r = os.fdopen(to_chrome, "wb", buffering=0), os.fdopen(from_chrome, "rb", buffering=0)
        self._next = 0
        self._buf = b""

    def call(self, method: str, params: dict | None = None, session: str | None = None,
             timeout_s: float = 30.0) -> dict:
        self._next += 1
        msg: dict = {"id": self._next, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        self._w.write(json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for reply in self._read():
                if reply.get("id") == self._next:
                    if "error" in reply:
                        raise BrowserError(f"{method}: {reply['error']}")
                    return reply.get("result", {})
        raise BrowserError(f"{method}: no reply within {seconds(timeout_s)}")

    def _read(self):
        while b"\0" not in self._buf:
            chunk = self._r.read(1 << 16)
            if not chunk:
                raise BrowserError("chromium closed the DevTools pipe")
            self._buf += chunk
        *done, self._buf = self._buf.split(b"\0")
        return [json.loads(m) for m in done if m]


def capture(url: str, out_png: Path, ready: Callable[["object"], bool], timeout_s: float = 90.0,
            size: tuple[int, int] = (1280, 800), every_s: float = 1.0, settle_s: float = 2.0) -> bool:
    """Open ``url``, screenshot every ``every_s`` until ``ready(PIL.Image)`` is true; then wait
    ``settle_s`` and write a last screenshot to ``out_png``. Returns whether ``ready`` held
    (the last screenshot is written either way, for the failure message)."""
    from PIL import Image

    exe = chromium_path()
    if exe is None:
        raise BrowserError("chromium is not installed")
    to_r, to_w = os.pipe()
    from_r, from_w = os.pipe()
    # move the child's ends above 4 so that dup2 onto 3 and 4 cannot clobber one another
    hi_r, hi_w = fcntl.fcntl(to_r, fcntl.F_DUPFD, 10), fcntl.fcntl(from_w, fcntl.F_DUPFD, 10)
    os.close(to_r)
    os.close(from_w)
    to_r, from_w = hi_r, hi_w
    with tempfile.TemporaryDirectory(prefix="swarm-chromium-") as profile:
        args = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
                "--remote-debugging-pipe", "about:blank"]

        def fds() -> None:  # in the child: fd 3 = commands in, fd 4 = replies out
            os.dup2(to_r, 3)
            os.dup2(from_w, 4)

        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                preexec_fn=fds, pass_fds=(3, 4, to_r, from_w))
        os.close(to_r)
        os.close(from_w)
        pipe = _Pipe(to_w, from_r)
        ok = False
        try:
            targets = pipe.call("Target.getTargets")["targetInfos"]
            page = next(t["targetId"] for t in targets if t["type"] == "page")
            sess = pipe.call("Target.attachToTarget", {"targetId": page, "flatten": True})["sessionId"]
            pipe.call("Emulation.setDeviceMetricsOverride",
                      {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False}, sess)
            pipe.call("Page.navigate", {"url": url}, sess)
            deadline = time.monotonic() + timeout_s
            png = b""
            while time.monotonic() < deadline:
                time.sleep(every_s)
                png = base64.b64decode(pipe.call("Page.captureScreenshot", {"format": "png"}, sess)["data"])
                if ready(Image.open(io.BytesIO(png)).convert("RGB")):
                    ok = True
                    time.sleep(settle_s)
                    png = base64.b64decode(pipe.call("Page.captureScreenshot", {"format": "png"}, sess)["data"])
                    break
            out_png.parent.mkdir(parents=True, exist_ok=True)
            out_png.write_bytes(png)
            return ok
        finally:
            try:
                pipe.call("Browser.close", timeout_s=5.0)
            except (BrowserError, OSError):
                pass
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
