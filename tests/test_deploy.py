"""deploy/ and router_config/ without running them: every Zenoh config loads,
the TLS server equals the tcp one but for its links, the access-control rules
cover the key space the code uses, the users and client passwords agree, the
systemd units verify, the compose file parses and names what it needs, and the
scripts are strict bash with --help."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
from pathlib import Path

import pytest
import zenoh

from dtem.mesh import keys
from zenohd_mesh import load_json5

REPO = Path(__file__).resolve().parents[1]
RC = REPO / "router_config"
DEPLOY = REPO / "deploy"
CLIENTS = {"robot": "node", "laptop": "node", "dashboard": "dashboard", "operator": "operator"}


@pytest.mark.parametrize("path", sorted(RC.glob("*.json5")), ids=lambda p: p.name)
def test_every_config_loads_in_zenoh(path: Path):
    zenoh.Config.from_file(str(path))
    doc = load_json5(path)
    assert doc["mode"] in ("peer", "client", "router")
    assert path.read_text().startswith("//"), "each config starts with a comment saying what it is"


def test_tls_server_is_the_server_over_tls():
    tcp, tls = load_json5(RC / "server.json5"), load_json5(RC / "server-tls.json5")
    for k in ("access_control", "plugins", "timestamping", "mode", "scouting", "plugins_loading"):
        assert tcp[k] == tls[k], k
    assert tcp["transport"]["auth"] == tls["transport"]["auth"]
    assert all(e.startswith("tls/") for e in tls["listen"]["endpoints"])
    assert {"listen_certificate", "listen_private_key"} <= set(tls["transport"]["link"]["tls"])


def users_example() -> dict[str, str]:
    lines = (DEPLOY / "zenoh-users.example").read_text().splitlines()
    return dict(line.split(":", 1) for line in lines if line.strip())


def test_users_subjects_and_client_passwords_agree():
    users = users_example()
    acl = load_json5(RC / "server.json5")["access_control"]
    subject_users = {u for s in acl["subjects"] for u in s["usernames"]}
    assert subject_users == set(users)
    for name, user in CLIENTS.items():
        doc = load_json5(RC / f"{name}.json5")
        assert doc["mode"] == "client"
        cred = doc["transport"]["auth"]["usrpwd"]
        assert cred["user"] == user and cred["password"] == users[user], name
        assert doc["connect"]["endpoints"] == ["tcp/10.77.0.1:7447"], name
        assert doc["scouting"]["multicast"]["enabled"] is False


def allowed(acl: dict, user: str, flow: str, message: str, key: str) -> bool:
    """The decision of zenoh's policy for one message: a matching deny wins, else
    a matching allow, else the default (deny)."""
    ke = zenoh.KeyExpr(key)
    subjects = {s["id"] for s in acl["subjects"] if user in s["usernames"]}
    rules = {r["id"]: r for r in acl["rules"]}
    mine = [rules[r] for p in acl["policies"] if set(p["subjects"]) & subjects for r in p["rules"]]
    hits = [
        r["permission"]
        for r in mine
        if flow in r["flows"]
        and message in r["messages"]
        and any(zenoh.KeyExpr(k).includes(ke) for k in r["key_exprs"])
    ]
    if "deny" in hits:
        return False
    return "allow" in hits or acl["default_permission"] == "allow"


def test_access_control_covers_the_key_space():
    acl = load_json5(RC / "server.json5")["access_control"]
    m, mod = "lab", "laser_front"
    node_puts = [
        keys.samples(m, mod),
        keys.events(m, mod),
        keys.activity(m, mod),
        keys.prediction(m, mod),
        keys.progress(m, mod),
        keys.stored_map(m, mod),
        keys.activity(m, "landmarks"),
    ]
    reads = [f"dtem/{m}/**", keys.activity_all(m), keys.nodes_all(m), keys.stores_all(m)]
    for k in node_puts:
        assert allowed(acl, "node", "ingress", "put", k), k
        assert not allowed(acl, "dashboard", "ingress", "put", k), k
    for k in reads:
        for user in ("node", "operator", "dashboard"):
            assert allowed(acl, user, "ingress", "declare_subscriber", k) or "@" in k, (user, k)
            assert allowed(acl, user, "ingress", "query", k) or "@" in k, (user, k)
    for user in ("node", "operator", "dashboard"):
        assert allowed(acl, user, "ingress", "declare_liveliness_subscriber", keys.nodes_all(m))
        assert allowed(acl, user, "egress", "liveliness_token", keys.node_token(m, mod, "ab12"))
    assert allowed(acl, "node", "ingress", "liveliness_token", keys.node_token(m, mod, "ab12"))
    assert allowed(acl, "node", "ingress", "declare_queryable", keys.live_map(m, mod))
    assert allowed(acl, "node", "ingress", "reply", keys.status(m, mod))
    landmarks = keys.samples(m, "landmarks")
    assert not allowed(acl, "node", "ingress", "put", landmarks)
    assert allowed(acl, "operator", "ingress", "put", landmarks)
    assert not allowed(acl, "operator", "ingress", "put", keys.stored_map(m, mod))
    for msg in ("put", "delete", "declare_queryable", "liveliness_token", "reply"):
        assert not allowed(acl, "dashboard", "ingress", msg, f"dtem/{m}/{mod}/status"), msg
    assert not allowed(acl, "stranger", "ingress", "declare_subscriber", f"dtem/{m}/**")
    assert not allowed(acl, "node", "ingress", "put", "elsewhere/thing")


def test_server_storage_keeps_the_maps_keys():
    st = load_json5(RC / "server.json5")["plugins"]["storage_manager"]["storages"]
    (storage,) = st.values()
    assert storage["volume"]["id"] == "rocksdb"
    ke = zenoh.KeyExpr(storage["key_expr"])
    assert ke.includes(zenoh.KeyExpr(keys.stored_map("lab", "laser_front")))
    assert not ke.intersects(zenoh.KeyExpr(keys.activity("lab", "laser_front")))


def env_file() -> dict[str, str]:
    out = {}
    for line in (DEPLOY / "dtem.env").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            k, sep, v = line.partition("=")
            assert sep and re.fullmatch(r"[A-Z_][A-Z0-9_]*", k), line
            out[k] = v
    return out


UNITS = sorted((DEPLOY / "systemd").glob("*.service"))


@pytest.mark.parametrize("unit", UNITS, ids=lambda p: p.name)
def test_systemd_unit(unit: Path, tmp_path: Path):
    cp = configparser.ConfigParser(strict=False, interpolation=None)
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read_string(unit.read_text())
    assert {"Unit", "Service", "Install"} <= set(cp.sections())
    svc = cp["Service"]
    assert svc["EnvironmentFile"] == "/etc/dtem/dtem.env"
    env = env_file()
    for var in re.findall(r"\$\{?([A-Z_][A-Z0-9_]*)", svc["ExecStart"]):
        assert var in env, f"{unit.name} uses ${var}, not in deploy/dtem.env"
    if shutil.which("systemd-analyze"):
        name = unit.name.replace("@.", "@laser_front.")
        (tmp_path / name).write_text(unit.read_text())
        r = subprocess.run(
            ["systemd-analyze", "verify", "--man=no", str(tmp_path / name)],
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0, r.stderr
        assert not [ln for ln in r.stderr.splitlines() if name in ln], r.stderr


def test_compose_file():
    import yaml  # of the test extra: missing is a failure, not a skip

    doc = yaml.safe_load((DEPLOY / "compose.yaml").read_text())
    services = doc["services"]
    assert set(services) == {"zenohd", "dtem-store"}
    z = services["zenohd"]
    assert "/etc/dtem/server.json5" in z["command"]
    assert "7447:7447/tcp" in z["ports"]
    assert z["environment"]["ZENOH_BACKEND_ROCKSDB_ROOT"].startswith("/var/lib/dtem")
    for name, s in services.items():
        assert (DEPLOY / s["env_file"]).is_file(), name
        assert "image" in s and "build" in s, name
        for v in s.get("volumes", []):
            src = v.split(":", 1)[0]
            assert src.startswith("/") or src in doc["volumes"], (name, v)
        text = s["build"]["dockerfile_inline"]
        for src in re.findall(r"COPY ((?:\S+ )+)\S+", text.replace("\\\n", " ")):
            for f in src.split():
                if not f.startswith("deploy/zenohd/") and f != ".":
                    assert (REPO / f).exists(), (name, f)
    assert services["dtem-store"]["profiles"] == ["store"]


@pytest.mark.parametrize(
    "script", [DEPLOY / "netns-mesh.sh", REPO / "tools" / "build-zenohd"], ids=lambda p: p.name
)
def test_scripts_strict_bash_with_help(script: Path):
    text = script.read_text()
    assert text.startswith("#!/usr/bin/env bash")
    assert "set -euo pipefail" in text
    subprocess.run(["bash", "-n", str(script)], check=True)
    r = subprocess.run(["bash", str(script), "--help"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0 and "Usage" in r.stdout
    if shutil.which("shellcheck"):
        subprocess.run(["shellcheck", "-S", "warning", str(script)], check=True)
