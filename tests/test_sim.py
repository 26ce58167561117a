"""The simulator: world format, ray casting, sensors, determinism, steps."""

from __future__ import annotations

import math

import numpy as np
import pytest
from dtem.tools.sim import (
    GLASS,
    POLE,
    WALL,
    SimConfig,
    WorldError,
    builtin_worlds,
    cast_rays,
    laser_sees,
    load_world,
    parse_world,
    simulate,
    sonar_sees,
)

BOX = """
name box
scale 0.5
route A B
landmark B door
map
##########
#A......B#
#........#
##########
"""


def test_world_format_cells_places_and_errors():
    w = parse_world(BOX)
    assert w.name == "box" and w.grid.shape == (4, 10) and w.scale == 0.5
    assert w.route == ("A", "B") and w.labels == {"B": "door"}
    assert w.places["A"] == (0.75, 1.25)  # column 1, row 1 of 4 (top row north)
    g = parse_world("scale 1\nroute A B\nmap\n#g#o\n#AB#\n")
    assert g.grid[0, 1] == GLASS and g.grid[0, 3] == POLE and g.grid[1, 0] == WALL
    with pytest.raises(WorldError, match="unknown cell"):
        parse_world("route A B\nmap\n#A?B#\n")
    with pytest.raises(WorldError, match="not on the map"):
        parse_world("route A Z\nmap\n#AB#\n")
    with pytest.raises(WorldError, match="no map"):
        parse_world("route A B\n")
    with pytest.raises(WorldError, match="unknown keyword"):
        parse_world("colour red\nroute A B\nmap\n#AB#\n")
    with pytest.raises(WorldError, match="no world"):
        load_world("nowhere")
    assert {"office", "aliased", "loop"} <= set(builtin_worlds())


def test_rays_hit_walls_at_the_right_distance():
    w = parse_world(BOX)
    opaque = w.grid == WALL
    # from (1.0, 1.0): walls at x = 0.5 and 4.5, y = 0.5 and 1.5
    ang = np.array([[0.0, math.pi, math.pi / 2, -math.pi / 2]])
    r, cos_inc = cast_rays(w, opaque, np.array([[1.0, 1.0]]), ang, 20.0)
    step = w.scale / 4
    assert np.allclose(r[0], [3.5, 0.5, 0.5, 0.5], atol=step)
    assert np.allclose(cos_inc[0], 1.0)  # head-on
    r, cos_inc = cast_rays(w, opaque, np.array([[1.0, 1.0]]), np.array([[0.2]]), 5.0)
    assert r[0, 0] == pytest.approx(0.5 / math.sin(0.2), abs=step)  # reaches the top wall
    assert cos_inc[0, 0] == pytest.approx(math.sin(0.2))  # a grazing ray
    r, _ = cast_rays(w, opaque, np.array([[1.0, 1.0]]), np.array([[0.0]]), 2.0)
    assert r[0, 0] == 2.0  # nothing within range: the maximum


def test_glass_is_seen_by_sonar_only_and_poles_by_laser_only():
    w = parse_world("scale 0.5\nroute A B\nmap\n############\n#A..g..o.B.#\n############\n")
    east = np.array([[0.0]])
    at = np.array([[0.75, 0.75]])  # the centre of place A
    laser, _ = cast_rays(w, laser_sees(w), at, east, 20.0)
    sonar, _ = cast_rays(w, sonar_sees(w), at, east, 20.0)
    assert laser[0, 0] == pytest.approx(3.5 - 0.75, abs=0.13)  # through the glass, to the pole
    assert sonar[0, 0] == pytest.approx(2.0 - 0.75, abs=0.13)  # echoed by the glass


def test_seeded_deterministic_and_sensors_independent():
    cfg = SimConfig(duration=30.0)
    a, b = simulate("loop", cfg, seed=3), simulate("loop", cfg, seed=3)
    for name in ("t", "poses", "laser", "sonar", "odometry", "landmarks"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    c = simulate("loop", cfg, seed=4)
    assert not np.array_equal(a.laser, c.laser)
    # more laser noise changes the laser, not the route or the sonar
    d = simulate("loop", SimConfig(duration=30.0, laser_noise=0.2), seed=3)
    assert np.array_equal(a.poses, d.poses) and np.array_equal(a.sonar, d.sonar)
    assert np.abs(a.laser - d.laser).mean() > 0.05


def test_route_speed_varies_and_landmarks_fire_on_entry():
    sim = simulate("office", SimConfig(duration=300.0), seed=1)
    v = sim.odometry[1:, 0]
    assert 0.2 < np.median(v) < 1.2 and v.std() > 0.05
    step = np.hypot(*np.diff(sim.poses[:, :2], axis=0).T)
    assert step.max() < 0.5  # no jumps
    fired = np.flatnonzero(sim.landmarks >= 0)
    assert fired.size >= 2
    assert np.all(np.diff(fired) > 1)  # once per entry, not at every step inside
    assert set(sim.landmark_labels) == {"kitchen", "lab", "printer", "meeting"}


def test_steps_are_like_log_steps_and_feed_learners():
    from dtem.core import Learner, Params
    from dtem.core.fusion import run_fused

    sim = simulate("loop", SimConfig(duration=60.0), seed=0)
    steps = list(sim.steps(["laser_left", "laser_right", "sonar", "odometry"]))
    t, samples, pose = steps[0]
    assert isinstance(t, float) and len(pose) == 3
    assert samples["laser_left"].dtype == np.float32 and samples["laser_left"].size == 90
    assert np.array_equal(samples["laser_right"], sim.laser[0, :90].astype(np.float32))
    assert samples["sonar"].size == 16 and samples["odometry"].size == 2
    p = Params.model_validate(
        {"default_modality": {"preprocess": {"kind": "quantiles", "bins": 8, "max_range": 6.0}}}
    )
    lrns = {m: Learner(p, modality=m) for m in ("laser_left", "sonar")}
    ups = run_fused(lrns, [(t, {m: s[m] for m in lrns}, ps) for t, s, ps in steps])
    assert all(ups[m] for m in lrns)
    scans = sim.scans()
    assert len(scans) == len(sim) and scans[5].pose == tuple(sim.poses[5])


def test_cli_writes_npz(tmp_path):
    from dtem.cli import main

    out = tmp_path / "s.npz"
    assert main(["sim", "--world", "loop", "--duration", "20", "--out", str(out)]) == 0
    z = np.load(out)
    assert z["laser"].shape == (80, 180) and z["poses"].shape == (80, 3)
