"""A three-host mesh through the real zenohd, in network namespaces
(deploy/netns-mesh.sh up --net-only): zenohd with the RocksDB storage on
``server``, mapper nodes and the replay feeder on ``robot``, a node and a
probe (the dashboard identity: it only subscribes and queries) on ``laptop``.

Faults: zenohd killed and restarted (maps kept by RocksDB, nodes reconnect by
themselves), and a partition of ``robot`` (its link down 10 s, then up).
Waiting is on the probe's events (liveliness, progress, query replies) and on
process output; the 10 s partition is the one deliberate hold."""

from __future__ import annotations

import shutil
import signal
import time
import uuid
from pathlib import Path

import pytest

from dtem import wire as w
from dtem.core import Learner
from dtem.mesh import keys
from zenohd_mesh import (
    ROUTER_CONFIG,
    Netns,
    Probe,
    Proc,
    Zenohd,
    client_config,
    dtem,
    iter_snapshots,
    require_netns,
    require_zenohd,
    users_file,
)

pytestmark = [pytest.mark.zenohd, pytest.mark.slow, pytest.mark.timeout(300)]

PORT = 7447


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    zdir = require_zenohd(plugins=True)
    require_netns()
    n = Netns(tmp_path_factory.mktemp("netns"))
    n.zdir = zdir  # type: ignore[attr-defined]
    try:
        yield n
    finally:
        n.down()


class Site:
    """One test's mesh: zenohd on ``server`` and the processes a test starts."""

    def __init__(self, net: Netns, tmp: Path, params: Path) -> None:
        self.net = net
        self.tmp = tmp
        self.params = params
        self.mesh = f"z{uuid.uuid4().hex[:6]}"
        self.ep = f"tcp/{Netns.SERVER}:{PORT}"
        self.users = users_file(tmp)
        self.rocksdb = tmp / "rocksdb"
        self.node_cfg = client_config(tmp, "node", self.ep)
        self.dash_cfg = client_config(tmp, "dashboard", self.ep)
        self.procs: list[Proc] = []
        self._n = 0
        self.zenohd: Zenohd | None = None
        self.probe: Probe | None = None

    def start_zenohd(self) -> Zenohd:
        self._n += 1
        z = Zenohd(
            self.net.zdir,  # type: ignore[attr-defined]
            ROUTER_CONFIG / "server.json5",
            self.tmp / f"zenohd-{self._n}.log",
            listen=[self.ep],
            users=self.users,
            rocksdb=self.rocksdb,
            ns=self.net.ns("server"),
        )
        z.wait_storage()
        self.zenohd = z
        return z

    def run(self, host: str, name: str, *args: str) -> Proc:
        self._n += 1
        p = Proc(dtem(*args), self.tmp / f"{name}-{self._n}.log", ns=self.net.ns(host))
        self.procs.append(p)
        return p

    def node(self, host: str, mod: str, *extra: str) -> Proc:
        assert self.probe is not None
        since = self.probe.mark()
        p = self.run(
            host,
            mod,
            "-v",
            "node",
            "--mesh",
            self.mesh,
            "--modality",
            mod,
            "--params",
            str(self.params),
            "--restore-timeout",
            "5",
            "--config",
            str(self.node_cfg),
            *extra,
        )
        self.wait_alive(mod, since=since, timeout=120)
        return p

    def wait_alive(self, mod: str, *, since: int, timeout: float = 60, alive: bool = True):
        assert self.probe is not None
        prefix = f"dtem/{self.mesh}/@nodes/{mod}/"
        return self.probe.wait(
            lambda e: e.get("ev") == "live" and e["key"].startswith(prefix) and e["alive"] is alive,
            timeout,
            since=since,
        )

    def feed(self, log: Path, start: int, limit: int) -> None:
        p = self.run(
            "robot",
            "feeder",
            "-v",
            "replay",
            str(log),
            "--publish",
            "--mesh",
            self.mesh,
            "--rate",
            "max",
            "--start",
            str(start),
            "--limit",
            str(limit),
            "--config",
            str(self.node_cfg),
        )
        rc = p.wait(180)
        assert rc == 0, p.tail()

    def status(self, mod: str) -> w.Status:
        assert self.probe is not None
        replies = [d for _, ok, d in self.probe.get(keys.status(self.mesh, mod)) if ok]
        assert replies, f"no status of {mod}"
        return w.decode(replies[0], (w.Status,))

    def live_map(self, mod: str, put: bool = False) -> w.Snapshot:
        assert self.probe is not None
        sel = keys.live_map(self.mesh, mod) + ("?snapshot=put" if put else "")
        snaps = list(iter_snapshots(self.probe.get(sel)))
        assert snaps, f"no live map of {mod}"
        return snaps[0]

    def stored(self, mod: str) -> w.Snapshot | None:
        assert self.probe is not None
        snaps = list(iter_snapshots(self.probe.get(keys.stored_map(self.mesh, mod))))
        assert len(snaps) <= 1
        return snaps[0] if snaps else None

    def wait_stored(self, mod: str, pred, timeout: float = 30.0) -> w.Snapshot:
        """Ask the storage until its snapshot of ``mod`` satisfies ``pred`` (it stores
        a put a moment after the node sent it)."""
        end = time.monotonic() + timeout
        snap = None
        while time.monotonic() < end:
            snap = self.stored(mod)
            if snap is not None and pred(snap):
                return snap
        raise AssertionError(f"stored {mod}: {snap and snap.header}")

    def close(self) -> None:
        if self.probe is not None:
            self.probe.close()
        for p in reversed(self.procs):
            p.stop(signal.SIGKILL)
        if self.zenohd is not None:
            self.zenohd.stop(signal.SIGKILL)


@pytest.fixture
def site(net, tmp_path, params_file):
    s = Site(net, tmp_path, params_file)
    try:
        yield s
    finally:
        s.close()


def test_maps_in_rocksdb_survive_router_restart_and_nodes_reconnect(site, replay_log, tmp_path):
    mods = ["laser_left", "laser_right"]
    z = site.start_zenohd()
    site.probe = Probe(site.dash_cfg, site.mesh, tmp_path / "probe.log", ns=site.net.ns("laptop"))
    for m in mods:
        site.node("robot", m, "--snapshot-every", "0")
    site.feed(replay_log, 0, 150)
    before = {}
    for m in mods:
        snap = site.live_map(m, put=True)
        site.wait_stored(m, lambda s, c=snap.header.created: s.header.created == c)
        before[m] = snap
        assert snap.header.samples == 150
    st0 = {m: site.status(m) for m in mods}
    assert all(st.stats["cross_edges"] > 0 for st in st0.values()), st0

    # zenohd killed: the probe sees the nodes go; zenohd restarted on the
    # RocksDB it had: the nodes come back by themselves
    since = site.probe.mark()
    z.stop(signal.SIGKILL)
    for m in mods:
        site.wait_alive(m, since=since, alive=False, timeout=30)
    # restart it on a copy of the database, as a restore from a file backup would
    backup = tmp_path / "rocksdb-backup"
    shutil.copytree(site.rocksdb, backup)
    site.rocksdb = backup
    since = site.probe.mark()
    t_restart = time.monotonic()
    site.start_zenohd()
    for m in mods:
        site.wait_alive(m, since=since, timeout=60)
    reconnect_s = time.monotonic() - t_restart

    # `dtem map get` (dashboard identity, on the laptop) reads the maps from RocksDB
    for m in mods:
        out = tmp_path / f"{m}.dtem"
        p = site.run(
            "laptop",
            "map-get",
            "map",
            "get",
            "--mesh",
            site.mesh,
            m,
            "-o",
            str(out),
            "--config",
            str(site.dash_cfg),
            "--timeout",
            "10",
        )
        assert p.wait(60) == 0, p.tail()
        assert out.read_bytes() == before[m].learner, f"{m}: stored map differs"
        Learner.from_bytes(out.read_bytes())

    # and the nodes go on mapping, fused, through the restarted router
    site.feed(replay_log, 150, 100)
    for m in mods:
        st = site.status(m)
        assert st.samples == 250 and not st.rejected, st
        assert st.lists_in > st0[m].lists_in
        assert st.stats["cross_edges"] >= st0[m].stats["cross_edges"]
    print(f"nodes reconnected {reconnect_s:.1f} s after zenohd restarted")


def test_partition_of_robot_heals_fusion_resumes_snapshots_intact(site, replay_log, tmp_path):
    site.start_zenohd()
    laptop = site.net.ns("laptop")
    site.probe = Probe(site.dash_cfg, site.mesh, tmp_path / "probe.log", ns=laptop)
    site.node("robot", "laser_left", "--snapshot-every", "1")
    site.node("laptop", "laser_right", "--snapshot-every", "1")
    site.feed(replay_log, 0, 120)
    st0 = {m: site.status(m) for m in ("laser_left", "laser_right")}
    assert st0["laser_right"].lists_in > 0 and st0["laser_left"].lists_in > 0
    stored0 = {
        m: site.wait_stored(m, lambda s: s.header.samples == 120)
        for m in ("laser_left", "laser_right")
    }

    # the robot's link goes down for 10 s
    since = site.probe.mark()
    t_down = time.monotonic()
    site.net.link("robot", "down")
    site.wait_alive("laser_left", since=since, alive=False, timeout=15)
    lost_s = time.monotonic() - t_down
    site.probe.wait(
        lambda e: (
            e.get("ev") == "progress"
            and e["modality"] == "laser_right"
            and "laser_left" not in e["peers"]
        ),
        10,
        since=since,
    )
    # meanwhile the server keeps the robot's last snapshot, whole
    snap = site.stored("laser_left")
    assert snap is not None and snap.learner == stored0["laser_left"].learner
    Learner.from_bytes(snap.learner)
    time.sleep(max(0.0, 10.0 - (time.monotonic() - t_down)))  # the partition itself
    since = site.probe.mark()
    t_up = time.monotonic()
    site.net.link("robot", "up")
    site.wait_alive("laser_left", since=since, timeout=30)
    site.probe.wait(
        lambda e: (
            e.get("ev") == "progress"
            and e["modality"] == "laser_right"
            and "laser_left" in e["peers"]
        ),
        15,
        since=since,
    )
    healed_s = time.monotonic() - t_up

    # fusion resumes across the router
    site.feed(replay_log, 120, 100)
    for m in ("laser_left", "laser_right"):
        st = site.status(m)
        assert st.samples == 220 and not st.rejected, st
        assert st.lists_in > st0[m].lists_in, (m, st.lists_in, st0[m].lists_in)
    # the periodic snapshots reach the storage again by themselves: each stored map
    # is whole, restores, and is the node's map
    for m in ("laser_left", "laser_right"):
        snap = site.wait_stored(m, lambda s: s.header.samples == 220)
        assert snap.header.created > stored0[m].header.created
        live = site.live_map(m)
        assert snap.learner == live.learner
        Learner.from_bytes(snap.learner)
    for p in site.procs:
        if p.alive():
            assert "Traceback" not in p.text()
    print(f"robot lost after {lost_s:.1f} s, back {healed_s:.1f} s after its link came up")
