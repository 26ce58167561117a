"""Helpers of the zenohd tests (tests/test_zenohd*.py): find the zenohd that
tools/build-zenohd built, write configs derived from router_config/, start
zenohd and dtem commands (in network namespaces or on loopback), and a probe
process that watches a mesh from inside a namespace.

Everything waits on events: a line in a process's output (read by a thread
as it comes), a message the probe reports, a query reply. Processes are ended
by their PID; namespaces are removed by deploy/netns-mesh.sh down.

Run as a script, this module is the probe: ``python tests/zenohd_mesh.py probe
--mesh M --config FILE``. It prints one JSON line per event on stdout
(``ready``, ``live`` liveliness changes of nodes, ``progress`` of nodes, and
answers) and reads commands from stdin: ``{"op": "get", "id": N, "sel": S}``,
``{"op": "put", "id": N, "key": K, "data": BASE64}``, ``{"op": "counts", "id": N}``
(messages seen per key under ``dtem/M/**``), ``{"op": "quit"}``.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
#: the configs under test (DTEM_ROUTER_CONFIG: another copy, e.g. the installed /etc/dtem)
ROUTER_CONFIG = Path(os.environ.get("DTEM_ROUTER_CONFIG", REPO / "router_config"))
NETNS_SCRIPT = REPO / "deploy" / "netns-mesh.sh"
USERS = {"node": "node-pw-t", "operator": "operator-pw-t", "dashboard": "dashboard-pw-t"}
ZENOHD_LOG = (
    "info,zenoh::net::routing::interceptor::access_control=trace,"
    "zenoh_transport::unicast::establishment=debug"
)
ANSI = re.compile(r"\x1b\[[0-9;]*m")
IN_CI = os.environ.get("CI", "").lower() == "true"


# ------------------------------------------------------------------ finding zenohd
def zenohd_dir() -> Path | None:
    """The directory of zenohd and its plugins: ``$DTEM_ZENOHD_DIR``, else the
    cache tools/build-zenohd fills (only when its STAMP says it is complete)."""
    env = os.environ.get("DTEM_ZENOHD_DIR")
    if env:
        return Path(env)
    cache = Path(os.environ.get("DTEM_CACHE", Path.home() / ".cache" / "dtem"))
    d = cache / "zenohd-1.10.2"
    return d if (d / "STAMP").is_file() else None


def require_zenohd(*, plugins: bool = False) -> Path:
    """The zenohd directory, or skip; under CI (``CI=true``) a missing zenohd is a
    failure, never a skip (.ci/run builds it)."""
    import pytest

    d = zenohd_dir()
    missing = []
    if d is None or not (d / "zenohd").is_file():
        missing.append("zenohd")
    elif plugins:
        for lib in ("libzenoh_plugin_storage_manager.so", "libzenoh_backend_rocksdb.so"):
            if not (d / lib).is_file():
                missing.append(lib)
    if missing:
        why = (
            f"{', '.join(missing)} not found (DTEM_ZENOHD_DIR={os.environ.get('DTEM_ZENOHD_DIR')!r}"
            f", cache {d}); build it with tools/build-zenohd"
        )
        if IN_CI:
            pytest.fail(f"CI=true and {why}", pytrace=False)
        pytest.skip(why)
    assert d is not None
    return d


def netns_available() -> str | None:
    """None when network namespaces can be made here, else why not."""
    if os.geteuid() != 0:
        return "not root"
    if shutil.which("ip") is None:
        return "no `ip` (iproute2)"
    name = f"dtemprobe{uuid.uuid4().hex[:6]}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"ip netns add failed: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], check=True)
    return None


def require_netns() -> None:
    """Skip without namespaces; under CI fail, unless DTEM_NO_NETNS=1 says so on purpose."""
    import pytest

    why = netns_available()
    if why is None:
        return
    if IN_CI and os.environ.get("DTEM_NO_NETNS") != "1":
        pytest.fail(f"CI=true and no network namespaces ({why}); set DTEM_NO_NETNS=1", False)
    pytest.skip(f"no network namespaces: {why}")


# ------------------------------------------------------------------ configs
def load_json5(path: Path) -> dict[str, Any]:
    import json5

    doc = json5.loads(path.read_text(encoding="utf-8"))
    assert isinstance(doc, dict), path
    return doc


def set_path(doc: dict[str, Any], path: str, value: Any) -> None:
    *head, last = path.split("/")
    for k in head:
        doc = doc.setdefault(k, {})
    doc[last] = value


def derive(src: str | Path, dst: Path, **values: Any) -> Path:
    """``router_config/src`` with ``values`` set (keys as ``a__b__c`` paths), written
    as JSON to ``dst``."""
    src = Path(src)
    doc = load_json5(src if src.is_absolute() else ROUTER_CONFIG / src)
    for k, v in values.items():
        set_path(doc, k.replace("__", "/"), v)
    dst.write_text(json.dumps(doc, indent=1), encoding="utf-8")
    return dst


def users_file(tmp: Path, users: dict[str, str] | None = None) -> Path:
    p = tmp / "users.txt"
    p.write_text("".join(f"{u}:{pw}\n" for u, pw in (users or USERS).items()), encoding="utf-8")
    p.chmod(0o600)
    return p


def client_config(
    tmp: Path, identity: str, endpoint: str, *, password: str | None = None, name: str = ""
) -> Path:
    """The router_config client file of ``identity`` (robot.json5 for ``node``),
    pointed at ``endpoint`` with the test password."""
    src = {"node": "robot.json5", "operator": "operator.json5", "dashboard": "dashboard.json5"}[
        identity
    ]
    dst = tmp / f"{name or identity}-client.json"
    return derive(
        src,
        dst,
        connect__endpoints=[endpoint],
        transport__auth__usrpwd__password=password or USERS[identity],
    )


# ------------------------------------------------------------------ processes
class Proc:
    """A subprocess (in namespace ``ns`` when given) whose merged output a thread
    reads line by line into a log file, so tests can wait for a line."""

    def __init__(
        self,
        argv: Sequence[str],
        log: Path,
        *,
        ns: str | None = None,
        env: dict[str, str] | None = None,
        stdin: bool = False,
    ) -> None:
        full = ["ip", "netns", "exec", ns, *argv] if ns else list(argv)
        self.log_path = log
        self.lines: list[str] = []
        self.cond = threading.Condition()
        self._logf = open(log, "w", encoding="utf-8")  # noqa: SIM115
        self.p = subprocess.Popen(
            full,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1", "NO_COLOR": "1", **(env or {})},
            text=True,
            bufsize=1,
        )
        self.pid = self.p.pid
        self.on_line: Callable[[str], None] | None = None
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for raw in self.p.stdout:
            line = ANSI.sub("", raw.rstrip("\n"))
            self._logf.write(line + "\n")
            self._logf.flush()
            if self.on_line is not None:
                self.on_line(line)
            with self.cond:
                self.lines.append(line)
                self.cond.notify_all()
        with self.cond:
            self.cond.notify_all()

    def wait_line(self, pattern: str, timeout: float = 60.0, *, start: int = 0) -> str:
        """The first line from index ``start`` matching the regex ``pattern``."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout
        with self.cond:
            i = start
            while True:
                while i < len(self.lines):
                    if rx.search(self.lines[i]):
                        return self.lines[i]
                    i += 1
                left = end - time.monotonic()
                if left <= 0 or (self.p.poll() is not None and not self._t.is_alive()):
                    break
                self.cond.wait(min(left, 1.0))
        raise AssertionError(f"no line /{pattern}/ in {self.log_path}:\n{self.tail()}")

    def count(self) -> int:
        with self.cond:
            return len(self.lines)

    def text(self) -> str:
        with self.cond:
            return "\n".join(self.lines)

    def tail(self, n: int = 40) -> str:
        with self.cond:
            return "\n".join(self.lines[-n:])

    def alive(self) -> bool:
        return self.p.poll() is None

    def send(self, sig: int) -> None:
        if self.p.poll() is None:
            os.kill(self.pid, sig)

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        self.send(sig)
        try:
            rc = self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            os.kill(self.pid, signal.SIGKILL)
            rc = self.p.wait(10)
        self._t.join(10)
        self._close_files()
        return rc

    def _close_files(self) -> None:
        for f in (self.p.stdin, self.p.stdout):
            if f is not None and not f.closed:
                with contextlib.suppress(BrokenPipeError):
                    f.close()
        self._logf.close()

    def wait(self, timeout: float) -> int:
        rc = self.p.wait(timeout)
        self._t.join(10)
        return rc


class Zenohd(Proc):
    """zenohd with a config, its plugins beside it, RocksDB under ``rocksdb``."""

    def __init__(
        self,
        zdir: Path,
        config: Path,
        log: Path,
        *,
        listen: Sequence[str],
        users: Path | None,
        rocksdb: Path | None = None,
        ns: str | None = None,
        cfg: Sequence[str] = (),
    ) -> None:
        argv = [str(zdir / "zenohd"), "-c", str(config)]
        for ep in listen:
            argv += ["--listen", ep]
        if users is not None:
            argv += ["--cfg", f"transport/auth/usrpwd/dictionary_file:{json.dumps(str(users))}"]
        for c in cfg:
            argv += ["--cfg", c]
        env = {"RUST_LOG": ZENOHD_LOG}
        if rocksdb is not None:
            env["ZENOH_BACKEND_ROCKSDB_ROOT"] = str(rocksdb)
        super().__init__(argv, log, ns=ns, env=env)
        self.wait_line(r"Zenoh can be reached at", 30)

    def wait_storage(self, timeout: float = 30.0) -> None:
        self.wait_line(r"Spawning storage 'dtem_maps'|storage.*dtem_maps", timeout)


def dtem(*args: str) -> list[str]:
    return [sys.executable, "-m", "dtem.cli", *args]


# ------------------------------------------------------------------ the probe (test side)
class Probe:
    """A Zenoh client in a namespace (or not) that reports a mesh's events."""

    def __init__(self, config: Path, mesh: str, log: Path, *, ns: str | None = None) -> None:
        self.events: list[dict[str, Any]] = []
        self.cond = threading.Condition()
        self._ids = iter(range(1, 1 << 30))
        self.proc = Proc(
            [
                sys.executable,
                str(Path(__file__).resolve()),
                "probe",
                "--mesh",
                mesh,
                "--config",
                str(config),
            ],
            log,
            ns=ns,
            stdin=True,
        )
        self.proc.on_line = self._on_line
        self.wait(lambda e: e.get("ev") == "ready", 60)

    def _on_line(self, line: str) -> None:
        if not line.startswith("{"):
            return
        try:
            ev = json.loads(line)
        except json.JSONDecodeError:
            return
        with self.cond:
            self.events.append(ev)
            self.cond.notify_all()

    def mark(self) -> int:
        with self.cond:
            return len(self.events)

    def wait(
        self, pred: Callable[[dict[str, Any]], bool], timeout: float = 30.0, *, since: int = 0
    ) -> dict[str, Any]:
        end = time.monotonic() + timeout
        with self.cond:
            i = since
            while True:
                while i < len(self.events):
                    if pred(self.events[i]):
                        return self.events[i]
                    i += 1
                left = end - time.monotonic()
                if left <= 0 or not self.proc.alive():
                    break
                self.cond.wait(min(left, 1.0))
        raise AssertionError(f"the awaited event did not come; probe log:\n{self.proc.tail()}")

    def _ask(self, cmd: dict[str, Any], timeout: float) -> dict[str, Any]:
        n = next(self._ids)
        since = self.mark()
        assert self.proc.p.stdin is not None
        self.proc.p.stdin.write(json.dumps({**cmd, "id": n}) + "\n")
        self.proc.p.stdin.flush()
        return self.wait(lambda e: e.get("id") == n, timeout + 10, since=since)

    def get(self, sel: str, timeout: float = 10.0) -> list[tuple[str, bool, bytes]]:
        ans = self._ask({"op": "get", "sel": sel, "timeout": timeout}, timeout)
        return [(r["key"], r["ok"], base64.b64decode(r["data"])) for r in ans["replies"]]

    def put(self, key: str, data: bytes) -> None:
        self._ask({"op": "put", "key": key, "data": base64.b64encode(data).decode()}, 10)

    def counts(self) -> dict[str, int]:
        return dict(self._ask({"op": "counts"}, 10)["counts"])

    def alive_nodes(self) -> set[str]:
        """Liveliness keys of nodes alive by the events so far."""
        alive: set[str] = set()
        with self.cond:
            for e in self.events:
                if e.get("ev") == "live":
                    (alive.add if e["alive"] else alive.discard)(e["key"])
        return alive

    def close(self) -> None:
        if self.proc.alive():
            assert self.proc.p.stdin is not None
            try:
                self.proc.p.stdin.write('{"op": "quit"}\n')
                self.proc.p.stdin.flush()
                self.proc.wait(20)
            except (BrokenPipeError, subprocess.TimeoutExpired):
                pass
        self.proc.stop(signal.SIGKILL)


# ------------------------------------------------------------------ namespaces
class Netns:
    """The three namespaces of deploy/netns-mesh.sh (``up --net-only``), unique names."""

    SERVER = "10.77.0.1"

    def __init__(self, run: Path) -> None:
        self.prefix = f"dt{uuid.uuid4().hex[:6]}-"
        self.run = run
        self._sh("up", "--net-only")

    def _sh(self, *args: str) -> None:
        subprocess.run(
            ["bash", str(NETNS_SCRIPT), *args, "--prefix", self.prefix, "--run-dir", str(self.run)],
            check=True,
            capture_output=True,
            text=True,
        )

    def ns(self, host: str) -> str:
        return self.prefix + host

    def link(self, host: str, state: str) -> None:
        self._sh("link", host, state)

    def down(self) -> None:
        self._sh("down")


# ------------------------------------------------------------------ the probe (agent side)
def _probe_main(argv: list[str]) -> int:
    import argparse

    from dtem import wire as w
    from dtem.mesh import keys
    from dtem.mesh.session import ZenohOptions, open_session
    from dtem.mesh.transport import ZenohTransport

    ap = argparse.ArgumentParser()
    ap.add_argument("cmd", choices=["probe"])
    ap.add_argument("--mesh", required=True)
    ap.add_argument("--config", required=True)
    a = ap.parse_args(argv)
    out_lock = threading.Lock()

    def emit(ev: dict[str, Any]) -> None:
        with out_lock:
            sys.stdout.write(json.dumps(ev) + "\n")
            sys.stdout.flush()

    tp = ZenohTransport(open_session(ZenohOptions(config=a.config)))
    counts: dict[str, int] = {}
    lock = threading.Lock()

    def on_any(s: Any) -> None:
        with lock:
            counts[s.key] = counts.get(s.key, 0) + 1

    def on_progress(s: Any) -> None:
        try:
            p = w.decode(s.payload, (w.Progress,))
        except Exception as exc:
            emit({"ev": "bad", "key": s.key, "error": str(exc)})
            return
        emit({"ev": "progress", **p.model_dump(mode="json")})

    handles = [
        tp.subscribe(f"dtem/{a.mesh}/**", on_any),
        tp.subscribe(keys.progress_all(a.mesh), on_progress),
        tp.watch(keys.nodes_all(a.mesh), lambda k, al: emit({"ev": "live", "key": k, "alive": al})),
    ]
    emit({"ev": "ready", "zid": tp.zid})
    for line in sys.stdin:
        cmd = json.loads(line)
        op = cmd.get("op")
        if op == "quit":
            break
        if op == "get":
            replies = tp.get(cmd["sel"], timeout=float(cmd.get("timeout", 10)))
            emit(
                {
                    "id": cmd["id"],
                    "replies": [
                        {"key": r.key, "ok": r.ok, "data": base64.b64encode(r.payload).decode()}
                        for r in replies
                    ],
                }
            )
        elif op == "put":
            tp.put(cmd["key"], base64.b64decode(cmd["data"]))
            emit({"id": cmd["id"], "ok": True})
        elif op == "counts":
            with lock:
                emit({"id": cmd["id"], "counts": dict(counts)})
    for h in handles:
        h.close()
    tp.close()
    return 0


def iter_snapshots(replies: list[tuple[str, bool, bytes]]) -> Iterator[Any]:
    from dtem import wire as w

    for _, ok, data in replies:
        if ok:
            yield w.decode(data, (w.Snapshot,), max_size=None)


def drain(q: queue.SimpleQueue[Any]) -> list[Any]:
    out = []
    while True:
        try:
            out.append(q.get_nowait())
        except queue.Empty:
            return out


if __name__ == "__main__":
    sys.path.insert(0, str(REPO / "node"))
    raise SystemExit(_probe_main(sys.argv[1:]))
