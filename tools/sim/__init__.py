"""``dtem sim``: a seeded 2D robot simulator (corridors, rooms, laser, sonar, odometry).

A **world** is an ASCII occupancy grid with a scale (metres per cell), named
places and a route through them. A robot drives the route (shortest paths
between the places, smoothed, at a speed that varies per leg and along it),
and its sensors are sampled at a fixed rate:

- **laser**: a planar laser of ``beams`` beams over the forward 180° (first
  beam rightmost, as in the CARMEN logs), Gaussian range noise, dropouts (a
  dropped beam reads the maximum range, "no return");
- **sonar**: a ring of ``sonars`` sonars, each a cone of ``cone_deg``; a cone
  reads the minimum range over its rays that return an echo; a ray meeting a
  surface at more than ``max_incidence_deg`` from its normal is reflected away
  (specular miss), and a cone without an echo reads the maximum range;
- **odometry**: forward speed and turn rate (m/s, rad/s) with Gaussian noise;
- **landmarks**: the class of a labelled place, once each time the robot
  enters the place's radius (scripted manual input).

Steps are ``(t, {modality: sample}, pose)`` exactly as
:func:`dtem.tools.publish.log_steps` yields them (float32 samples), so they feed
learners in process (:func:`dtem.core.fusion.run_fused`) or a mesh through
:class:`dtem.mesh.feeder.Feeder` (``dtem sim --publish``). Modality names:
``laser``, ``laser_left``, ``laser_right``, ``NAME=START:STOP`` (beams of the
laser), ``sonar``, ``odometry``, ``landmarks``.

World files (``tools/worlds/*.txt``)
------------------------------------
::

    # a comment
    name office            # optional, default: the file's stem
    scale 0.5              # metres per cell
    route A B C A D        # places to visit in order (at least two)
    landmark A kitchen     # optional: place A is the landmark "kitchen"
    map                    # the grid follows, one row a line, top row = north
    ##########
    #A..#...B#
    #...g..o.#
    ##########

Cells: ``#`` wall (seen by laser and sonar), ``g`` glass (sonar only: the
laser passes through), ``o`` thin poles (laser only: too thin for a sonar
echo), ``.`` or a space free, ``A``-``Z`` a named free place. Outside the grid
is wall. ``x`` grows to the east (columns), ``y`` to the north (rows).

Everything is a pure function of the world, the configuration and the seed:
one random generator per sensor (spawned from the seed), so changing one
sensor's noise leaves the route and the other sensors unchanged.
"""

from __future__ import annotations

# world (the grid format), route, sensors, config, run (a drive), cli (dtem sim);
# the public names are re-exported here, as they were from the one sim.py
from .cli import register
from .config import SimConfig
from .run import SimRun, simulate
from .sensors import cast_rays, laser_sees, sonar_sees
from .world import (
    FREE,
    GLASS,
    POLE,
    WALL,
    World,
    WorldError,
    builtin_worlds,
    load_world,
    parse_world,
)

__all__ = [
    "FREE",
    "GLASS",
    "POLE",
    "WALL",
    "SimConfig",
    "SimRun",
    "World",
    "WorldError",
    "builtin_worlds",
    "cast_rays",
    "laser_sees",
    "load_world",
    "parse_world",
    "register",
    "simulate",
    "sonar_sees",
]
