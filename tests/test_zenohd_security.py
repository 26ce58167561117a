"""The server's security through the real zenohd (router_config/server.json5 and
server-tls.json5, on loopback with a unique port): passwords, access control by
identity, TLS. Every denial must be visible in zenohd's log."""

from __future__ import annotations

import json
import subprocess
import threading
from collections.abc import Callable
from pathlib import Path

import pytest
import zenoh
from dtem.tools.meshtool import wait_subscriber

from zenohd_mesh import ROUTER_CONFIG, USERS, Zenohd, client_config, require_zenohd, users_file

pytestmark = [pytest.mark.zenohd, pytest.mark.slow, pytest.mark.timeout(120)]


@pytest.fixture
def server(tmp_path: Path, new_port: Callable[[], int]):
    zdir = require_zenohd(plugins=True)
    ep = f"tcp/127.0.0.1:{new_port()}"
    z = Zenohd(
        zdir,
        ROUTER_CONFIG / "server.json5",
        tmp_path / "zenohd.log",
        listen=[ep],
        users=users_file(tmp_path),
        rocksdb=tmp_path / "rocksdb",
    )
    z.wait_storage()
    yield z, ep
    assert z.stop() in (0, -15), z.tail()


def session(tmp: Path, identity: str, ep: str, **kw) -> zenoh.Session:
    return zenoh.open(zenoh.Config.from_file(str(client_config(tmp, identity, ep, **kw))))


def test_wrong_password_and_unknown_user_refused(server, tmp_path):
    z, ep = server
    with pytest.raises(zenoh.ZError):
        session(tmp_path, "node", ep, password="not-the-password", name="wrong")
    z.wait_line(r"UsrPwd extension .*Invalid password", 10)
    users = tmp_path / "intruder.json"
    conf = json.loads(client_config(tmp_path, "node", ep, name="intruder").read_text())
    conf["transport"]["auth"]["usrpwd"].update(user="intruder", password="x")
    users.write_text(json.dumps(conf))
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh.Config.from_file(str(users)))
    z.wait_line(r"UsrPwd extension .*Invalid user", 10)
    # and without credentials at all
    bare = tmp_path / "bare.json"
    del conf["transport"]["auth"]
    bare.write_text(json.dumps(conf))
    with pytest.raises(zenoh.ZError):
        zenoh.open(zenoh.Config.from_file(str(bare)))
    # the right password is let in
    session(tmp_path, "node", ep).close()


class Seen:
    """Samples a subscriber got, to wait on."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, s: zenoh.Sample) -> None:
        with self.cond:
            self.items.append((str(s.key_expr), s.payload.to_bytes()))
            self.cond.notify_all()

    def wait_for(self, item: tuple[str, bytes], timeout: float = 10.0) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: item in self.items, timeout)


def put_when_matched(sess: zenoh.Session, key: str, payload: bytes) -> None:
    """Put once the router has told this client of a subscriber (a client only
    sends where someone listens)."""
    pub = wait_subscriber(sess, key, 10)
    assert pub is not None, f"no subscriber matched {key}"
    pub.put(payload)
    pub.undeclare()


def test_access_control_by_identity(server, tmp_path):
    z, ep = server
    m = "acl"
    node = session(tmp_path, "node", ep)
    op = session(tmp_path, "operator", ep)
    dash = session(tmp_path, "dashboard", ep)
    watcher = session(tmp_path, "dashboard", ep, name="watcher")
    seen = Seen()
    sub = watcher.declare_subscriber(f"dtem/{m}/**", seen)
    try:
        # a node publishes its outputs and maps
        put_when_matched(node, f"dtem/{m}/laser/activity", b"node-activity")
        put_when_matched(node, f"dtem/{m}/laser/samples", b"node-sample")
        put_when_matched(node, f"dtem/{m}/maps/laser", b"node-map")
        assert seen.wait_for((f"dtem/{m}/laser/activity", b"node-activity"))
        assert seen.wait_for((f"dtem/{m}/maps/laser", b"node-map"))
        # only an operator gives landmarks
        put_when_matched(op, f"dtem/{m}/landmarks/samples", b"operator-landmark")
        assert seen.wait_for((f"dtem/{m}/landmarks/samples", b"operator-landmark"))
        mark = z.count()
        put_when_matched(node, f"dtem/{m}/landmarks/samples", b"node-landmark")
        z.wait_line(
            rf"Username\(node\).* is unauthorized to Put \(ingress\) on dtem/{m}/landmarks/samples",
            10,
            start=mark,
        )
        # a dashboard can put nothing, declare nothing to serve, hold no token
        mark = z.count()
        put_when_matched(dash, f"dtem/{m}/laser/samples", b"dash-sample")
        put_when_matched(dash, f"dtem/{m}/maps/laser", b"dash-map")
        z.wait_line(
            rf"Username\(dashboard\).* unauthorized to Put \(ingress\) on dtem/{m}/laser/samples",
            10,
            start=mark,
        )
        z.wait_line(
            rf"Username\(dashboard\).* is unauthorized to Put \(ingress\) on dtem/{m}/maps/laser",
            10,
            start=mark,
        )
        q = dash.declare_queryable(f"dtem/{m}/fake/status", lambda q: None)
        tok = dash.liveliness().declare_token(f"dtem/{m}/@nodes/fake/0")
        z.wait_line(
            rf"Username\(dashboard\).* is unauthorized to Declare/Undeclare Queryable \(ingress\)"
            rf" on dtem/{m}/fake/status",
            10,
            start=mark,
        )
        z.wait_line(
            r"Username\(dashboard\).* is unauthorized to Declare/Undeclare Liveliness Token", 10
        )
        # but it reads: the storage answers it, with the node's map and not its own
        replies = [r.ok for r in dash.get(f"dtem/{m}/maps/laser", timeout=5) if r.ok]
        assert [r.payload.to_bytes() for r in replies] == [b"node-map"]
        # nobody serves the denied queryable: a get of it from the watcher ends empty
        assert not [r for r in watcher.get(f"dtem/{m}/fake/status", timeout=2) if r.ok]
        q.undeclare()
        tok.undeclare()
        # the denied puts never reached a subscriber (they were dropped on the way in)
        got = {p for _, p in seen.items}
        assert not got & {b"node-landmark", b"dash-sample", b"dash-map"}, got
        # no identity reaches keys outside dtem/**
        mark = z.count()
        outside = wait_subscriber(node, "other/thing", 2)
        assert outside is None  # the router declares no subscriber outside dtem/**
        watcher.declare_subscriber("other/**", seen)
        z.wait_line(
            r"Username\(dashboard\).* unauthorized to Declare Subscriber \(ingress\) on other/",
            10,
            start=mark,
        )
    finally:
        sub.undeclare()
        for s in (node, op, dash, watcher):
            s.close()


def make_certs(d: Path) -> dict[str, Path]:
    """A CA, and a server certificate for 127.0.0.1 and 10.77.0.1 signed by it."""
    d.mkdir(parents=True, exist_ok=True)

    def ssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=d)

    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=dtem test CA",
        "-keyout", "ca.key", "-out", "ca.pem")  # fmt: skip
    ssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=dtem-server",
        "-keyout", "server.key", "-out", "server.csr")  # fmt: skip
    (d / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,IP:10.77.0.1,DNS:localhost\n")
    ssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
        "-CAcreateserial", "-days", "2", "-extfile", "ext.cnf", "-out", "server.pem")  # fmt: skip
    ssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=other CA",
        "-keyout", "other.key", "-out", "other.pem")  # fmt: skip
    return {k: d / f for k, f in [("ca", "ca.pem"), ("cert", "server.pem"), ("key", "server.key"),
                                   ("other", "other.pem")]}  # fmt: skip


def test_tls_variant(tmp_path, new_port):
    zdir = require_zenohd(plugins=True)
    certs = make_certs(tmp_path / "certs")
    ep = f"tls/127.0.0.1:{new_port()}"
    z = Zenohd(
        zdir,
        ROUTER_CONFIG / "server-tls.json5",
        tmp_path / "zenohd.log",
        listen=[ep],
        users=users_file(tmp_path),
        rocksdb=tmp_path / "rocksdb",
        cfg=[
            f"transport/link/tls/listen_certificate:{json.dumps(str(certs['cert']))}",
            f"transport/link/tls/listen_private_key:{json.dumps(str(certs['key']))}",
        ],
    )
    try:
        z.wait_storage()

        def tls_client(identity: str, ca: Path, name: str) -> zenoh.Session:
            path = client_config(tmp_path, identity, ep, name=name)
            conf = json.loads(path.read_text())
            conf["transport"]["link"]["tls"] = {"root_ca_certificate": str(ca)}
            path.write_text(json.dumps(conf))
            return zenoh.open(zenoh.Config.from_file(str(path)))

        node = tls_client("node", certs["ca"], "node-tls")
        dash = tls_client("dashboard", certs["ca"], "dash-tls")
        try:
            key = "dtem/tls/maps/laser"
            pub = wait_subscriber(node, key, 10)  # the storage's subscriber
            assert pub is not None
            pub.put(b"over-tls")
            pub.undeclare()
            ok: list[bytes] = []
            for _ in range(50):  # the storage may store it a moment after the put
                ok = [r.ok.payload.to_bytes() for r in dash.get(key, timeout=2) if r.ok]
                if ok:
                    break
            assert ok == [b"over-tls"]
        finally:
            node.close()
            dash.close()
        # a server certificate from an unknown CA is refused by the client
        with pytest.raises(zenoh.ZError):
            tls_client("node", certs["other"], "node-untrusted")
        # and a password is still needed over TLS
        with pytest.raises(zenoh.ZError):
            path = client_config(tmp_path, "node", ep, password="wrong", name="tls-wrong")
            conf = json.loads(path.read_text())
            conf["transport"]["link"]["tls"] = {"root_ca_certificate": str(certs["ca"])}
            path.write_text(json.dumps(conf))
            zenoh.open(zenoh.Config.from_file(str(path)))
        z.wait_line(r"Invalid password", 10)
    finally:
        z.stop()
    assert USERS["node"] not in z.text()  # the log never shows a password
