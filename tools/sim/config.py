"""What the simulator does: every setting of a drive, with its default."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "SimConfig",
]


@dataclass(frozen=True)
class SimConfig:
    """What the simulator does; every field has a default (see ``dtem sim --help``)."""

    duration: float = 600.0
    """Seconds to drive; the route is repeated as often as needed."""
    rate: float = 4.0
    """Samples per second (every sensor)."""
    speed: float = 0.6
    """Mean forward speed, m/s; each leg gets a factor in [1 - speed_spread, 1 + speed_spread]."""
    speed_spread: float = 0.35
    clearance: float = 0.75
    """Metres the route keeps from obstacles where the map allows."""
    beams: int = 180
    laser_range: float = 20.0
    laser_noise: float = 0.01
    """Standard deviation of the laser's range noise, m."""
    laser_dropout: float = 0.0
    """Probability that a beam reads the maximum range."""
    sonars: int = 16
    cone_deg: float = 25.0
    rays_per_cone: int = 7
    sonar_range: float = 6.0
    sonar_noise: float = 0.03
    """Standard deviation of the sonar's range noise, m (plus 1 % of the range)."""
    sonar_dropout: float = 0.02
    max_incidence_deg: float = 60.0
    odometry_noise: float = 0.02
    """Standard deviation of the odometry's speed (m/s) and turn rate (rad/s) noise."""
    landmark_radius: float = 1.5
    """A landmark input fires when the robot comes within this many metres of its place."""
