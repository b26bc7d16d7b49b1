"""Where a Rerun recording goes: the bundled web viewer on loopback, a native viewer, or nothing.

Rerun 0.41's Python ``serve_grpc`` / ``serve_web_viewer`` bind 0.0.0.0 and take no bind
address. The ``rerun`` CLI shipped in the same wheel does (``--bind``), so we start it as a
child process -- ``rerun --serve-web --bind 127.0.0.1 --port GRPC --web-viewer-port WEB`` -- and
the SDK streams into its gRPC proxy with a ``GrpcSink``. Both servers (gRPC proxy and the
HTTP server of the web viewer) then listen on 127.0.0.1 only; ``bind="0.0.0.0"`` exposes them
deliberately. The child's gRPC server keeps the run in memory (``server_memory_limit``), so a
browser opened after the run still sees it all, as long as the child lives.

The child runs with ``CI=1`` in its environment: Rerun's viewer then keeps its usage
analytics off (it would otherwise report to Rerun's servers); nothing else changes.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from world.words import seconds

__all__ = ["ServedViewer", "serve_viewer", "spawn_native", "has_display", "free_port", "rerun_cli", "ViewerError"]

LOOPBACK = "127.0.0.1"


class ViewerError(RuntimeError):
    """The viewer process did not come up."""


def rerun_cli() -> list[str]:
    """The ``rerun`` CLI of the installed wheel, as an argv prefix: the binary itself when found
    (``.venv/bin/rerun`` is a Python wrapper that runs it as a child)."""
    try:
        import rerun_cli as _cli

        binary = Path(_cli.__file__).with_name("rerun")
        if binary.exists() and os.access(binary, os.X_OK):
            return [str(binary)]
    except ImportError:
        pass
    exe = Path(sys.executable).with_name("rerun")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("rerun")
    if found:
        return [found]
    return [sys.executable, "-m", "rerun_cli"]


def free_port(host: str = LOOPBACK) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) or sys.platform in ("darwin", "win32")


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env["CI"] = env.get("CI") or "1"  # Rerun: no usage analytics from the viewer
    env.pop("FORCE_RERUN_ANALYTICS", None)
    env.setdefault("TELEMETRY_ENABLED", "false")
    return env


def _wait_listening(ports: list[int], proc: subprocess.Popen, log: Path, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    pending = list(ports)
    while pending:
        if proc.poll() is not None:
            raise ViewerError(f"rerun viewer exited with status {proc.returncode}:\n"
                              f"{log.read_text(errors='replace')[-1500:]}")
        if time.monotonic() > deadline:
            os.killpg(proc.pid, signal.SIGKILL)
            raise ViewerError(f"rerun viewer did not listen on {pending} within {seconds(timeout_s)}")
        port = pending[0]
        try:
            with socket.create_connection((LOOPBACK, port), timeout=0.5):
                pending.pop(0)
        except OSError:
            time.sleep(0.1)


@dataclass
class ServedViewer:
    """A running ``rerun`` child: a gRPC proxy (SDKs log into it) and, for the web viewer, HTTP."""

    proc: subprocess.Popen
    bind: str
    grpc_port: int
    web_port: int | None
    log_path: Path

    @property
    def grpc_url(self) -> str:
        """Where the SDK connects (always via loopback: the child runs on this host)."""
        return f"rerun+http://{LOOPBACK}:{self.grpc_port}/proxy"

    @property
    def web_url(self) -> str | None:
        if self.web_port is None:
            return None
        return f"http://{LOOPBACK}:{self.web_port}/?url={urllib.parse.quote(self.grpc_url, safe='')}"

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self, timeout_s: float = 5.0) -> None:
        """Stop the viewer and anything it started (it runs in its own process group)."""
        if self.proc.poll() is None:
            self._signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self._signal(signal.SIGKILL)
                self.proc.wait()

    def _signal(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass
        self.log_path.unlink(missing_ok=True)

    def __enter__(self) -> ServedViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _start(args: list[str], ports: list[int], bind: str, grpc_port: int, web_port: int | None,
           timeout_s: float) -> ServedViewer:
    log = Path(tempfile.mkstemp(prefix="swarm-rerun-", suffix=".log")[1])
    with log.open("wb") as fh:
        proc = subprocess.Popen([*rerun_cli(), *args], stdin=subprocess.DEVNULL, stdout=fh, stderr=fh,
                                env=_child_env(), start_new_session=True)
    try:
        _wait_listening(ports, proc, log, timeout_s)
    except BaseException:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        raise
    return ServedViewer(proc, bind, grpc_port, web_port, log)


def serve_viewer(bind: str = LOOPBACK, grpc_port: int = 0, web_port: int = 0,
                 server_memory_limit: str = "1GiB", timeout_s: float = 30.0) -> ServedViewer:
    """Start Rerun's bundled web viewer and its gRPC proxy, both bound to ``bind``.

    Port 0 picks a free port. The web viewer works offline (its files are in the wheel).
    """
    grpc_port = grpc_port or free_port()
    web_port = web_port or free_port()
    args = ["--serve-web", "--bind", bind, "--port", str(grpc_port), "--web-viewer-port", str(web_port),
            "--server-memory-limit", server_memory_limit]
    return _start(args, [grpc_port, web_port], bind, grpc_port, web_port, timeout_s)


def spawn_native(bind: str = LOOPBACK, grpc_port: int = 0, timeout_s: float = 30.0) -> ServedViewer:
    """Open the native viewer (needs a display); it listens for the SDK on ``bind:grpc_port``."""
    if not has_display():
        raise ViewerError("no display (DISPLAY / WAYLAND_DISPLAY unset): cannot open the native viewer")
    grpc_port = grpc_port or free_port()
    args = ["--bind", bind, "--port", str(grpc_port), "--expect-data-soon"]
    return _start(args, [grpc_port], bind, grpc_port, None, timeout_s)
