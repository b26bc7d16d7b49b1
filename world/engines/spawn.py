"""Starting and reaping OS processes: what the processes engine (launch.py) and the vehicles
engine (vehicles.py) share. Every child logs to its own file, dies with its launcher
(``SWARM_LAUNCHER_PID``, agent/cli.py), and is reaped however the run ends."""

from __future__ import annotations

import ctypes
import json
import os
import queue
import random
import select
import signal
import socket
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, NoReturn

import agent.cli

__all__ = ["STAGGER_S", "free_port", "free_udp_block", "reap", "child_env", "Children", "Forked", "descendants",
           "AGENT_START_ENV", "AGENT_NAME"]

AGENT_START_ENV = "SWARM_AGENT_START"
"""``fork`` (default): agent processes are forked from one fork server per launcher that has
imported the agent's code once; ``exec``: each is a new ``python -m agent.cli`` (a fresh
interpreter importing everything again: ~0.3 s of CPU per process, 15 s to start 120 on 2 cores)."""

AGENT_NAME = b"swarm-agent"
"""The process name (``/proc/PID/comm``, ``ps -o comm``, ``top``) of a forked agent process."""

STAGGER_S = 0.02
"""Pause between starting two agent processes."""


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_all(procs: list[subprocess.Popen], timeout_s: float) -> list[subprocess.Popen]:
    """Wait up to ``timeout_s`` in all for ``procs``; the ones still running."""
    deadline = time.monotonic() + timeout_s
    left = [pr for pr in procs if pr.poll() is None]
    while left and time.monotonic() < deadline:
        time.sleep(0.02)
        left = [pr for pr in left if pr.poll() is None]
    return left


def free_udp_block(n: int) -> int:
    """A base port with n free consecutive UDP ports on 127.0.0.1 (checked a moment ago)."""
    for _ in range(200):
        base = random.randint(20000, 60000 - n)
        socks = []
        try:
            for i in range(n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no block of free UDP ports on 127.0.0.1")


def reap(procs: list[subprocess.Popen], grace_s: float = 10.0, term_s: float = 3.0) -> None:
    """Let ``procs`` exit on their own for ``grace_s`` in all, then terminate the rest at once,
    then kill whatever still runs ``term_s`` later (one deadline for all, not one per process:
    30 agents each given their own 0.1 s made an interrupted run take 3 s more)."""
    left = _wait_all(procs, grace_s)
    for pr in left:
        pr.terminate()
    for pr in _wait_all(left, term_s):
        pr.kill()
        pr.wait()


def child_env() -> dict[str, str]:
    """The environment of a launched child: dies with this process, small Zenoh runtimes, unbuffered."""
    env = dict(os.environ)
    env["SWARM_LAUNCHER_PID"] = str(os.getpid())  # agents die with the launcher (agent/cli.py)
    # Small Zenoh runtimes: many sessions share 2 cores (~10% faster lockstep, docs/benchmarks.md).
    env.setdefault("ZENOH_RUNTIME", "(app: (worker_threads: 1), tx: (worker_threads: 1), rx: (worker_threads: 1))")
    env.setdefault("PYTHONUNBUFFERED", "1")
    if env.pop("PYTHONDONTWRITEBYTECODE", None) and "PYTHONPYCACHEPREFIX" not in env:
        # Without bytecode every agent process compiles every module again (~0.2 s of CPU each, 30 s
        # for 120 processes on 2 cores): keep the bytecode, but out of the source tree.
        env["PYTHONPYCACHEPREFIX"] = str(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                                         / "swarmsense" / "pycache")
    return env


def descendants(pid: int | None = None) -> list[int]:
    """Every live process below ``pid`` (default: this one): children, theirs, and so on (forked
    agents are children of the fork server, a child of the launcher)."""
    pid = os.getpid() if pid is None else pid
    kids: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                kids.setdefault(int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]), []).append(int(d.name))
            except (OSError, ValueError, IndexError):
                continue
    out, todo = [], list(kids.get(pid, []))
    while todo:
        p = todo.pop()
        out.append(p)
        todo += kids.get(p, [])
    return out


class _ForkServer:
    """One per launcher process, started at its first forked agent: ``python -m
    world.engines.spawn`` (a clean interpreter that has imported agent.cli and never opens a
    Zenoh session, so forking it is safe). Asked on its stdin (one JSON line: argv, env, log),
    it forks a child that runs ``agent.cli.main(argv)`` and answers the pid on its stdout; it
    reaps its children and reports each exit status (``{"exit": pid, "code": returncode}``,
    negative for a signal, as Popen's). It exits when the launcher closes its stdin (the
    launcher exited, or was killed), and its children, asked for SIGTERM when their parent dies
    (agent/cli.py ``die_with_launcher``), follow it."""

    def __init__(self) -> None:
        env = child_env()
        self.proc = subprocess.Popen([sys.executable, "-m", "world.engines.spawn"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, env=env)
        self.codes: dict[int, int] = {}
        self._pids: "queue.SimpleQueue[int | str]" = queue.SimpleQueue()
        self._lock = threading.Lock()
        threading.Thread(target=self._read, name="swarm-fork-server", daemon=True).start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            msg = json.loads(line)
            if "exit" in msg:
                self.codes[msg["exit"]] = msg["code"]
            else:
                self._pids.put(msg.get("pid", msg.get("error", "?")))
        self._pids.put("the fork server exited")

    def fork(self, argv: list[str], env: dict[str, str], log: Path) -> int:
        with self._lock:  # one request and its answer at a time
            try:
                self.proc.stdin.write((json.dumps({"argv": argv, "env": env, "log": str(log)}) + "\n").encode())
                self.proc.stdin.flush()
            except (BrokenPipeError, ValueError) as e:
                raise OSError(f"the agents' fork server is gone: {e}") from e
            pid = self._pids.get(timeout=60)
        if not isinstance(pid, int):
            raise OSError(f"the agents' fork server could not fork: {pid}")
        return pid


_SERVER: _ForkServer | None = None


def _fork_server() -> _ForkServer:
    global _SERVER
    if _SERVER is None or _SERVER.proc.poll() is not None:
        _SERVER = _ForkServer()
    return _SERVER


def _child(argv: list[str], env: dict[str, str], log: str) -> NoReturn:
    """In a forked child of the fork server: become ``swarm-agent ARGV`` with ``env``, stdin from
    /dev/null, stdout and stderr into ``log`` (as ``Children.start`` starts a process), then exit
    with its status; never returns into the server's loop."""
    code: object = 1
    try:
        signal.set_wakeup_fd(-1)  # the server's SIGCHLD wake-up is not the agent's
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        for fd in _WAKE:
            os.close(fd)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        null = os.open(os.devnull, os.O_RDONLY)
        out = os.open(log, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
        for fd, to in ((null, 0), (out, 1), (out, 2)):
            os.dup2(fd, to)
        os.close(null)
        os.close(out)
        sys.stdin = open(os.devnull)
        sys.stdout = open(1, "w", buffering=1, closefd=False)
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        os.environ.clear()
        os.environ.update(env)
        if sys.platform.startswith("linux"):
            ctypes.CDLL(None).prctl(15, AGENT_NAME, 0, 0, 0)  # 15 = PR_SET_NAME: ps / top show swarm-agent
        sys.argv = ["swarm-agent", *argv]
        code = agent.cli.main(argv)
    except SystemExit as e:
        code = e.code
    except BaseException:  # as the interpreter would: the traceback, status 1
        traceback.print_exc()
        code = 1
    finally:
        if isinstance(code, str):
            print(code, file=sys.stderr)
            code = 1
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(0 if code is None else code if isinstance(code, int) else 1)


_WAKE: tuple[int, ...] = ()
"""The fork server's SIGCHLD wake-up pipe (read end, write end); closed in each child."""


def _serve() -> None:
    """The fork server's loop (``python -m world.engines.spawn``): fork on request, report exits.
    It sleeps until a request or a child's exit (SIGCHLD, through a wake-up pipe), not on a poll."""
    global _WAKE
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is for the launcher and the agents, not for us
    requests, answers = sys.stdin.buffer, sys.stdout
    children: set[int] = set()
    wake_r, wake_w = _WAKE = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # the handler does nothing: the wake-up byte is the point
    signal.set_wakeup_fd(wake_w)

    def reap() -> None:
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                return
            if pid == 0:
                return
            children.discard(pid)
            answers.write(json.dumps({"exit": pid, "code": os.waitstatus_to_exitcode(status)}) + "\n")
            answers.flush()

    while True:
        ready, _, _ = select.select([requests, wake_r], [], [], 5.0)  # 5 s: a missed wake-up costs no more
        if wake_r in ready:
            try:
                while os.read(wake_r, 512):
                    pass
            except BlockingIOError:
                pass
        reap()
        if requests not in ready:
            continue
        line = requests.readline()
        if not line:  # the launcher is gone: so are we (the children get SIGTERM, PR_SET_PDEATHSIG)
            return
        req = json.loads(line)
        try:
            pid = os.fork()
        except OSError as e:
            answers.write(json.dumps({"error": str(e)}) + "\n")
            answers.flush()
            continue
        if pid == 0:
            _child(req["argv"], req["env"], req["log"])
        children.add(pid)
        answers.write(json.dumps({"pid": pid}) + "\n")
        answers.flush()


class Forked:
    """An agent process forked by the fork server, with the parts of ``subprocess.Popen`` the
    launchers use (``pid``, ``args``, ``poll``, ``wait``, ``returncode``, ``send_signal``,
    ``terminate``, ``kill``): a signal's death is a negative return code, as Popen's."""

    def __init__(self, argv: list[str], env: dict[str, str], log: Path) -> None:
        self.args = ["swarm-agent", *argv]
        self._server = _fork_server()
        self.pid = self._server.fork(list(argv), env, log)

    @property
    def returncode(self) -> int | None:
        return self._server.codes.get(self.pid)

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.returncode is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout)
            time.sleep(0.01)
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.returncode is None:  # never a pid that may have been reused
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)


class Children:
    """The child processes of one run, each logging to ``logs/<name>.log``."""

    def __init__(self, logs: Path) -> None:
        self.logs = logs
        self.logs.mkdir(parents=True, exist_ok=True)
        self.env = child_env()
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def _fresh_log(self, name: str) -> Path:
        """``<logs>/<name>.log``, emptied: where a child's stdout and stderr go, started either way."""
        log = self.logs / f"{name}.log"
        log.write_bytes(b"")
        return log

    def start(self, name: str, cmd: list[str]) -> subprocess.Popen:
        out = open(self._fresh_log(name), "ab")
        pr = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=out, stderr=out, env=self.env)
        out.close()  # the child holds its own copy
        self.procs.append((name, pr))
        return pr

    def start_agent(self, name: str, argv: list[str]) -> subprocess.Popen | Forked:
        """``swarm-agent ARGV``: forked from the fork server (``AGENT_START_ENV`` = ``fork``, the
        default on Linux), or a new ``python -m agent.cli ARGV`` (``exec``)."""
        how = os.environ.get(AGENT_START_ENV, "fork" if sys.platform.startswith("linux") else "exec")
        if how not in ("fork", "exec"):
            raise ValueError(f"{AGENT_START_ENV}={how!r}: must be 'fork' or 'exec'")
        if how == "exec":
            return self.start(name, [sys.executable, "-m", "agent.cli", *argv])
        pr = Forked(argv, self.env, self._fresh_log(name))
        self.procs.append((name, pr))
        return pr

    def tail(self, name: str, chars: int = 800) -> str:
        return (self.logs / f"{name}.log").read_text(errors="replace")[-chars:]

    def crashed(self, prefix: str = "agent-", wait_s: float = 1.0) -> tuple[str, int, str] | None:
        """(name, status, log tail) of the first child named ``prefix...`` that exited with an
        error of its own (status > 0: a traceback, not a signal such as an injected kill),
        waiting up to ``wait_s`` for one whose session is already gone to be reaped."""
        deadline = time.monotonic() + wait_s
        while True:
            for name, pr in self.procs:
                code = pr.poll()
                if name.startswith(prefix) and code is not None and code > 0:
                    return name, code, self.tail(name, 2000)  # room for a traceback
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)

    def check(self, error: Callable[[str, int, str], Exception]) -> None:
        """Raise ``error(name, status, log tail)`` for the first child that has exited."""
        for name, pr in self.procs:
            code = pr.poll()
            if code is not None:
                raise error(name, code, self.tail(name))

    def reap(self, grace_s: float = 10.0, term_s: float = 3.0) -> None:
        reap([pr for _, pr in self.procs], grace_s, term_s)


if __name__ == "__main__":
    _serve()
