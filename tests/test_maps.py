"""`dtem map ls` and `dtem map get` over real Zenoh: from the store, live, every
format, and the three failures (missing key, unreachable mesh, corrupt snapshot)."""

from __future__ import annotations

import json
import time

import msgpack
import networkx as nx
import pytest
from dtem.tools.publish import split_scans

from dtem import wire as w
from dtem.cli import main
from dtem.core import Learner
from dtem.mesh import keys
from dtem.mesh.feeder import Feeder

pytestmark = [pytest.mark.mesh, pytest.mark.slow, pytest.mark.timeout(180)]


def test_map_ls_get_formats_and_errors(
    mesh, freiburg_scans, params_file, tmp_path, capsys, new_port
):
    mesh.store(tmp_path / "maps.db")
    mesh.node("laser_left", "--params", str(params_file), "--snapshot-every", "0")
    feeder = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    feeder.wait_ready(storage=True, timeout=60)
    feeder.feed(list(split_scans(freiburg_scans[:80], ["laser_left"])))
    feeder.close()
    # two stored versions: on request, then after 20 more scans
    sel = keys.live_map(mesh.name, "laser_left") + "?snapshot=put"
    first = w.decode(mesh.transport.get(sel)[0].payload, (w.Snapshot,), max_size=None)
    feeder = Feeder(mesh.transport, mesh.name, ["laser_left"], sync=False, rate=None)
    feeder.wait_ready(timeout=30)
    feeder.feed(list(split_scans(freiburg_scans[80:100], ["laser_left"])))
    feeder.close()
    second = w.decode(mesh.transport.get(sel)[0].payload, (w.Snapshot,), max_size=None)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:  # until the store's writer has both (replies, no sleep)
        r = mesh.transport.get(keys.stored_map(mesh.name, "laser_left") + "?versions")
        if r and len(msgpack.unpackb(r[0].payload)) == 2:
            break
    z = ["--mesh", mesh.name, "--connect", mesh.endpoint]

    assert main(["map", "ls", *z, "--json"]) == 0
    (row,) = json.loads(capsys.readouterr().out)["maps"]
    assert row["modality"] == "laser_left" and len(row["versions"]) == 2 and row["live"]
    assert row["samples"] == 100 and row["counts"] == second.header.counts
    assert main(["map", "ls", *z]) == 0
    assert "laser_left" in capsys.readouterr().out

    out = tmp_path / "m.dtem"
    assert main(["map", "get", *z, "laser_left", "-o", str(out)]) == 0
    assert out.read_bytes() == second.learner
    assert Learner.from_bytes(out.read_bytes()).stats()["samples"] == 100
    assert main(["map", "get", *z, "laser_left", "--version", "1", "-o", str(out)]) == 0
    assert out.read_bytes() == first.learner
    assert main(["map", "get", *z, "laser_left", "--version", "-1", "-o", str(out)]) == 0
    assert out.read_bytes() == first.learner
    gml = tmp_path / "m.graphml"
    assert main(["map", "get", *z, "laser_left", "--format", "graphml", "-o", str(gml)]) == 0
    g = nx.read_graphml(gml)
    assert g.number_of_nodes() >= second.header.counts["receptors"]
    capsys.readouterr()
    assert main(["map", "get", *z, "laser_left", "--live", "--format", "json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["header"]["modality"] == "laser_left"
    assert len(doc["receptors"]) == doc["stats"]["receptors"] == second.header.counts["receptors"]

    # failures: one line on stderr, exit 2
    def fails(*argv: str) -> str:
        assert main(list(argv)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, err
        return err[0]

    assert "no map at" in fails("map", "get", *z, "sonar")
    assert "no version 7" in fails("map", "get", *z, "laser_left", "--version", "7")
    mesh.transport.put(keys.stored_map(mesh.name, "broken"), b"\x93 not a snapshot")
    mesh.transport.put(
        keys.stored_map(mesh.name, "damaged"),
        w.encode(w.Snapshot(header=second.header, learner=second.learner[:-40])),
    )
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not mesh.transport.get(
        keys.stored_map(mesh.name, "damaged")
    ):
        pass  # until the store has it (each get is answered by the store's writer)
    assert "not a dtem snapshot" in fails("map", "get", *z, "broken")
    assert "corrupt snapshot" in fails("map", "get", *z, "damaged")
    assert "no node of 'nobody'" in fails("map", "get", *z, "nobody", "--live", "--timeout", "1")
    nowhere = ["--mesh", mesh.name, "--connect", f"tcp/127.0.0.1:{new_port()}"]
    assert "no storage answers" in fails("map", "get", *nowhere, "laser_left", "--timeout", "1")
    assert "no storage answers" in fails("map", "ls", *nowhere, "--timeout", "1")
