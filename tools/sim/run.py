"""One simulated drive: the sensors sampled along the route, and its steps."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dtem.core.types import Pose

from .config import SimConfig
from .route import trajectory
from .sensors import cast_rays, laser_sees, sonar_sees
from .world import World, load_world

__all__ = [
    "SimRun",
    "Step",
    "simulate",
]


Step = tuple[float, dict[str, np.ndarray], Pose | None]


@dataclass(frozen=True, eq=False)
class SimRun:
    """One simulated drive: per step ``t`` ``(n,)``, ``poses`` ``(n, 3)``, and the
    sensors' readings ``laser`` ``(n, beams)``, ``sonar`` ``(n, sonars)``,
    ``odometry`` ``(n, 2)``; ``landmarks`` ``int64`` ``(n,)`` is the landmark class
    entered at the step (-1 for none), ``landmark_labels`` names the classes."""

    world: World
    config: SimConfig
    seed: int
    t: np.ndarray
    poses: np.ndarray
    laser: np.ndarray
    sonar: np.ndarray
    odometry: np.ndarray
    landmarks: np.ndarray
    landmark_labels: tuple[str, ...]
    laser_angles: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def steps(self, modalities: Sequence[str] = ("laser",)) -> Iterator[Step]:
        """``(t, {modality: float32 sample}, pose)`` per step, as ``log_steps``.

        ``landmarks`` has a sample (``[class]``) only at the steps where the robot
        enters a landmark's radius.
        """
        from dtem.tools.publish import splitter

        laser_parts = []
        other = []
        for spec in modalities:
            name = spec.partition("=")[0]
            if name in ("sonar", "odometry", "landmarks"):
                other.append(name)
            else:
                laser_parts.append(splitter(spec))
        for i in range(len(self)):
            samples: dict[str, np.ndarray] = {}
            for name, f in laser_parts:
                samples[name] = np.ascontiguousarray(f(self.laser[i]), dtype=np.float32)
            for name in other:
                if name == "sonar":
                    samples[name] = self.sonar[i].astype(np.float32)
                elif name == "odometry":
                    samples[name] = self.odometry[i].astype(np.float32)
                elif self.landmarks[i] >= 0:
                    samples[name] = np.array([self.landmarks[i]], dtype=np.float32)
            p = self.poses[i]
            yield float(self.t[i]), samples, (float(p[0]), float(p[1]), float(p[2]))

    def scans(self) -> list[Any]:
        """The laser readings as :class:`dtem.tools.logs.Scan` objects (with the true
        poses), for :mod:`dtem.tools.evaluate`'s ground truth and baselines."""
        from dtem.tools.logs import Scan

        a0, a1 = float(self.laser_angles[0]), float(self.laser_angles[-1])
        return [
            Scan(
                t=float(self.t[i]),
                ranges=self.laser[i].astype(np.float64),
                pose=(float(p[0]), float(p[1]), float(p[2])),
                max_range=self.config.laser_range,
                index=i,
                angle_min=a0,
                angle_max=a1,
            )
            for i, p in enumerate(self.poses)
        ]

    def save(self, path: str | Path) -> None:
        """Write every array and the configuration to an ``.npz`` file."""
        meta = {
            "world": self.world.name,
            "seed": self.seed,
            "config": self.config.__dict__,
            "landmark_labels": list(self.landmark_labels),
        }
        np.savez_compressed(
            path,
            t=self.t,
            poses=self.poses,
            laser=self.laser,
            sonar=self.sonar,
            odometry=self.odometry,
            landmarks=self.landmarks,
            laser_angles=self.laser_angles,
            meta=np.array(json.dumps(meta)),
        )


def simulate(
    world: World | str | Path, config: SimConfig | None = None, *, seed: int = 0
) -> SimRun:
    """Drive ``world`` (a :class:`World`, a built-in name or a file) with ``config``.

    Deterministic in ``(world, config, seed)``.
    """
    w = world if isinstance(world, World) else load_world(world)
    cfg = config or SimConfig()
    r_route, r_laser, r_sonar, r_odom = (
        np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(4)
    )
    poses, motion = trajectory(w, cfg, r_route)
    n = poses.shape[0]
    t = np.round(np.arange(n) / cfg.rate, 6)

    # laser: walls and poles
    laser_angles = np.linspace(-np.pi / 2, np.pi / 2, cfg.beams)
    laser_opaque = laser_sees(w)
    laser = np.empty((n, cfg.beams))
    chunk = 128
    for a in range(0, n, chunk):
        p = poses[a : a + chunk]
        r, _ = cast_rays(w, laser_opaque, p[:, :2], p[:, 2:3] + laser_angles, cfg.laser_range)
        laser[a : a + chunk] = r
    laser += r_laser.normal(0.0, cfg.laser_noise, size=laser.shape) if cfg.laser_noise else 0.0
    if cfg.laser_dropout:
        laser[r_laser.random(laser.shape) < cfg.laser_dropout] = cfg.laser_range
    np.clip(laser, 0.0, cfg.laser_range, out=laser)

    # sonar: walls and glass, specular misses, min over each cone
    centres = np.arange(cfg.sonars) * (2 * np.pi / cfg.sonars)
    spread = np.radians(cfg.cone_deg) * (np.linspace(-0.5, 0.5, cfg.rays_per_cone))
    sonar_angles = (centres[:, None] + spread[None, :]).reshape(-1)
    sonar_opaque = sonar_sees(w)
    cos_max = math.cos(math.radians(cfg.max_incidence_deg))
    sonar = np.empty((n, cfg.sonars))
    chunk = 128
    for a in range(0, n, chunk):
        p = poses[a : a + chunk]
        r, cos_inc = cast_rays(w, sonar_opaque, p[:, :2], p[:, 2:3] + sonar_angles, cfg.sonar_range)
        r = np.where(cos_inc >= cos_max, r, cfg.sonar_range)
        sonar[a : a + chunk] = r.reshape(p.shape[0], cfg.sonars, cfg.rays_per_cone).min(axis=2)
    noise = cfg.sonar_noise + 0.01 * sonar
    sonar += r_sonar.normal(0.0, 1.0, size=sonar.shape) * noise
    if cfg.sonar_dropout:
        sonar[r_sonar.random(sonar.shape) < cfg.sonar_dropout] = cfg.sonar_range
    np.clip(sonar, 0.0, cfg.sonar_range, out=sonar)

    odometry = motion + r_odom.normal(0.0, cfg.odometry_noise, size=motion.shape)

    # landmarks: entering a labelled place's radius
    labels = tuple(sorted(set(w.labels.values())))
    landmarks = np.full(n, -1, dtype=np.int64)
    for place, label in sorted(w.labels.items()):
        px, py = w.places[place]
        inside = np.hypot(poses[:, 0] - px, poses[:, 1] - py) <= cfg.landmark_radius
        enter = inside & ~np.concatenate([[False], inside[:-1]])
        landmarks[enter & (landmarks < 0)] = labels.index(label)
    return SimRun(
        world=w,
        config=cfg,
        seed=seed,
        t=t,
        poses=poses,
        laser=laser,
        sonar=sonar,
        odometry=odometry,
        landmarks=landmarks,
        landmark_labels=labels,
        laser_angles=laser_angles,
    )
