"""Fixtures the tests share (tests never import each other, nor this file):
free ports, Zenoh sessions on loopback with multicast off, node/store
subprocesses (ended by PID at teardown), waiting on liveliness instead of
sleeping, the real logs, and the learner-against-oracle comparison.
Seeded input streams are in ``streams.py``, the zenohd helpers in
``zenohd_mesh.py``."""

from __future__ import annotations

import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data"
FREIBURG = (DATA / "carmen" / "freiburg-079-corrected.log.gz").resolve()

#: learner parameters the mesh tests map the laser halves with
TEST_PARAMS: dict[str, Any] = {
    "default_modality": {
        "preprocess": {"kind": "quantiles", "bins": 18, "max_range": 10.0, "smooth": 3}
    }
}


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def new_port() -> Callable[[], int]:
    """A callable that gives a port nothing listens on (one per call)."""
    return free_port


@pytest.fixture
def replay_log() -> Path:
    """freiburg-079, or the ACES log shipped with the package without ../shared/data."""
    aces = Path(__file__).resolve().parents[1] / "tools" / "data" / "aces-corrected.log.gz"
    return FREIBURG if FREIBURG.is_file() else aces


def _same_update(u: Any, v: Any, where: object) -> None:
    """Two learners' Updates agree: ids, counts and poses exactly, floats within 1e-9."""
    assert (u is None) == (v is None), where
    if u is None or v is None:
        return
    assert (u.t, u.cls, u.pose, u.created, u.receptors, u.edges) == (
        v.t,
        v.cls,
        v.pose,
        v.created,
        v.receptors,
        v.edges,
    ), where
    assert u.similarity == pytest.approx(v.similarity, abs=1e-9), where
    assert u.continuity == pytest.approx(v.continuity, abs=1e-9), where
    assert [(h.id, h.seq_id, h.pose, h.sensors) for h in u.hypotheses] == [
        (h.id, h.seq_id, h.pose, h.sensors) for h in v.hypotheses
    ], where
    for h, k in zip(u.hypotheses, v.hypotheses, strict=True):
        assert h.activity == pytest.approx(k.activity, abs=1e-9), where
    assert [(p.id, p.cls, p.kept) for p in u.imagined] == [
        (p.id, p.cls, p.kept) for p in v.imagined
    ], where
    for p, q in zip(u.imagined, v.imagined, strict=True):
        assert p.t == pytest.approx(q.t, abs=1e-9) and p.activity == pytest.approx(
            q.activity, abs=1e-9
        )


@pytest.fixture
def assert_same() -> Callable[[Any, Any, object], None]:
    """``assert_same(u, v, where)``: the numba learner's Update ``u`` against the
    reference's ``v`` (or None against None); ``where`` names the step on failure."""
    return _same_update


@pytest.fixture
def freiburg() -> Path:
    if not FREIBURG.is_file():
        pytest.skip(f"{FREIBURG} is absent (../shared/data is not mounted)")
    return FREIBURG


@pytest.fixture(scope="session")
def freiburg_scans() -> list[Any]:
    """The first 1000 scans of freiburg-079, read once."""
    import gc
    import warnings

    if not FREIBURG.is_file():
        pytest.skip(f"{FREIBURG} is absent (../shared/data is not mounted)")
    from dtem.tools.logs import read_scans

    with warnings.catch_warnings():
        # tools/logs.py leaves the gzip's raw file to the collector (reported);
        # finalise it here, where that warning is not an error
        warnings.simplefilter("ignore", ResourceWarning)
        scans = read_scans(FREIBURG)
        out = list(itertools.islice(scans, 1000))
        scans.close()  # type: ignore[attr-defined]
        del scans
        gc.collect()
    return out


@pytest.fixture
def test_params():
    from dtem.core import Params

    return Params.model_validate(TEST_PARAMS)


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    p = tmp_path / "params.json"
    p.write_text(json.dumps(TEST_PARAMS), encoding="utf-8")
    return p


class Liveliness:
    """Tokens seen on a key expression, with waiting on changes."""

    def __init__(self) -> None:
        self.alive: set[str] = set()
        self.cond = threading.Condition()
        self.log: list[tuple[str, bool, float]] = []

    def __call__(self, key: str, alive: bool) -> None:
        import time

        with self.cond:
            (self.alive.add if alive else self.alive.discard)(key)
            self.log.append((key, alive, time.monotonic()))
            self.cond.notify_all()

    def wait_for(self, pred: Callable[[set[str]], bool], timeout: float = 20.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: pred(self.alive), timeout)


@dataclass
class Mesh:
    """A loopback mesh: the test process listens on ``port``, the rest connect."""

    name: str
    port: int
    tmp: Path
    transport: Any = None
    procs: list[subprocess.Popen[bytes]] = field(default_factory=list)
    nodes: Liveliness = field(default_factory=Liveliness)
    stores: Liveliness = field(default_factory=Liveliness)
    _n: Any = field(default_factory=itertools.count)

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def _spawn(self, module: str, args: list[str], tag: str) -> subprocess.Popen[bytes]:
        logf = open(self.tmp / f"{tag}-{next(self._n)}.log", "wb")  # noqa: SIM115
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        p = subprocess.Popen(
            [sys.executable, "-m", module, "-v", *args, "--connect", self.endpoint],
            stdout=logf,
            stderr=subprocess.STDOUT,
            env=env,
        )
        p.logfile = logf  # type: ignore[attr-defined]
        self.procs.append(p)
        return p

    def node(self, modality: str, *extra: str, wait: bool = True) -> subprocess.Popen[bytes]:
        before = self.node_keys(modality)
        p = self._spawn(
            "dtem.tools.node_cmd",
            ["--mesh", self.name, "--modality", modality, "--restore-timeout", "3", *extra],
            modality,
        )
        if wait:
            ok = self.nodes.wait_for(lambda a: len(self.node_keys(modality) - before) > 0, 60)
            assert ok, f"node {modality} did not come up: {self.log_of(p)}"
        return p

    def store(self, db: Path, *extra: str) -> subprocess.Popen[bytes]:
        p = self._spawn(
            "dtem.tools.store_cmd", ["--mesh", self.name, "--db", str(db), *extra], "store"
        )
        assert self.stores.wait_for(lambda a: len(a) > 0, 60), self.log_of(p)
        return p

    def node_keys(self, modality: str) -> set[str]:
        from dtem.mesh import keys

        with self.nodes.cond:
            return {k for k in self.nodes.alive if (keys.node_of(k) or ("",))[0] == modality}

    def log_of(self, p: subprocess.Popen[bytes]) -> str:
        p.logfile.flush()  # type: ignore[attr-defined]
        return Path(p.logfile.name).read_text(errors="replace")[-4000:]  # type: ignore[attr-defined]

    def stop(self, p: subprocess.Popen[bytes], sig: int = signal.SIGTERM) -> int:
        p.send_signal(sig)
        return p.wait(30)


@pytest.fixture
def mesh(tmp_path: Path) -> Iterator[Mesh]:
    from dtem.mesh import keys
    from dtem.mesh.session import loopback_options, open_session
    from dtem.mesh.transport import ZenohTransport

    m = Mesh(name=f"t{uuid.uuid4().hex[:8]}", port=free_port(), tmp=tmp_path)
    m.transport = ZenohTransport(open_session(loopback_options(m.port, listen=True)))
    handles = [
        m.transport.watch(keys.nodes_all(m.name), m.nodes),
        m.transport.watch(keys.stores_all(m.name), m.stores),
    ]
    try:
        yield m
    finally:
        for p in m.procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
            p.logfile.close()  # type: ignore[attr-defined]
        for h in handles:
            h.close()
        m.transport.close()
