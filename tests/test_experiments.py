"""The experiments: the registry and CLI, and one experiment (reduced) run through
real Zenoh node processes giving the same figures as in process."""

from __future__ import annotations

import json
import signal

import pytest
from dtem.tools.experiments import EXPERIMENTS, e2_fusion
from dtem.tools.experiments.common import InProcess, params_for

MODS = ["laser", "sonar"]


def test_list_names_every_experiment(capsys):
    from dtem.cli import main

    assert main(["experiment", "--list"]) == 0
    out = capsys.readouterr().out
    for name in EXPERIMENTS:
        assert name in out
    assert len(EXPERIMENTS) == 6


def test_params_keep_defaults_and_set_sensors():
    from dtem.core import Params

    p = params_for(["laser", "sonar"], c_t=0.0)
    assert p.c_t == 0.0 and p.c_a == Params().c_a
    assert p.modality("laser").preprocess.kind == "quantiles"
    assert p.modality("other") == Params().default_modality


@pytest.mark.slow
@pytest.mark.mesh
@pytest.mark.timeout(240)
def test_fusion_experiment_through_zenoh_nodes_equals_in_process(mesh, tmp_path):
    """Experiment 2, reduced (laser + sonar fused, 240 s simulated), through a store,
    two node processes and the lock-step feeder (source clock): same figures."""
    from dtem.tools.experiments.mesh import MeshBackend

    mesh.store(tmp_path / "maps.db")

    def start(mods, params_file):
        return [
            mesh.node(m, "--params", str(params_file), "--no-restore", "--snapshot-every", "0")
            for m in mods
        ]

    def stop(procs):
        for p in procs:
            assert mesh.stop(p, signal.SIGTERM) == 0, mesh.log_of(p)
        assert mesh.nodes.wait_for(lambda a: not a, 20)

    backend = MeshBackend(mesh.transport, mesh.name, start, stop)
    kw = {"duration": 240.0, "configs": [MODS]}
    on_mesh = e2_fusion.run(backend=backend, **kw)
    here = e2_fusion.run(backend=InProcess(), **kw)
    a, b = on_mesh["runs"][0], here["runs"][0]
    for m in MODS:
        assert a[m] == b[m], m  # AUC-PR, R@100P, R@99P, answered, correct, ...
        for k in ("receptors", "edges", "cross_edges", "events", "clusters"):
            assert a["stats"][m][k] == b["stats"][m][k], (m, k)
    assert a["laser_rooms"] == b["laser_rooms"]
    assert b["stats"]["laser"]["cross_edges"] > 0
    assert json.dumps(on_mesh, sort_keys=True) == json.dumps(here, sort_keys=True)
    print(f"lock-step over Zenoh: {backend.steps_per_s[0]:.0f} steps/s")
