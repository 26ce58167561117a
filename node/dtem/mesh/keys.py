"""The key space of a mesh (docs/architecture.md, "Key space").

``m`` is the mesh name, ``mod`` a modality name. Both must be single chunks of
a Zenoh key expression: no ``/``, ``*``, ``$``, ``#``, ``?``, or leading ``@``.
"""

from __future__ import annotations

import re

from dtem.core.errors import DtemError

__all__ = [
    "KeyNameError",
    "activity",
    "activity_all",
    "check_name",
    "events",
    "live_map",
    "modality_of",
    "node_of",
    "node_token",
    "nodes_all",
    "output_of",
    "prediction",
    "progress",
    "progress_all",
    "samples",
    "status",
    "store_of",
    "store_status",
    "store_token",
    "stored_map",
    "stored_maps_all",
    "stores_all",
    "stores_status_all",
]

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


class KeyNameError(DtemError, ValueError):
    """A mesh or modality name that cannot be a key chunk."""


def check_name(name: str, what: str = "name") -> str:
    """``name`` if it is a valid mesh or modality name, else raise :class:`KeyNameError`."""
    if not _NAME.match(name) or name.startswith("@"):
        raise KeyNameError(f"{what} {name!r}: use letters, digits, '_', '-', '.'")
    return name


def _k(m: str, *chunks: str) -> str:
    return "/".join(("dtem", m, *chunks))


def samples(m: str, mod: str) -> str:
    return _k(m, mod, "samples")


def events(m: str, mod: str) -> str:
    return _k(m, mod, "events")


def activity(m: str, mod: str) -> str:
    return _k(m, mod, "activity")


def activity_all(m: str) -> str:
    return _k(m, "*", "activity")


def prediction(m: str, mod: str) -> str:
    return _k(m, mod, "prediction")


def progress(m: str, mod: str) -> str:
    return _k(m, mod, "progress")


def progress_all(m: str) -> str:
    return _k(m, "*", "progress")


def live_map(m: str, mod: str) -> str:
    """The node's queryable for its map as it is now (``dtem/<m>/<mod>/map``)."""
    return _k(m, mod, "map")


def status(m: str, mod: str) -> str:
    return _k(m, mod, "status")


def stored_map(m: str, mod: str) -> str:
    """Where a node puts its snapshots and a storage keeps them (``dtem/<m>/maps/<mod>``)."""
    return _k(m, "maps", mod)


def stored_maps_all(m: str) -> str:
    """Every stored map of mesh ``m``."""
    return _k(m, "maps", "**")


def node_token(m: str, mod: str, zid: str) -> str:
    return _k(m, "@nodes", mod, zid)


def nodes_all(m: str) -> str:
    return _k(m, "@nodes", "*", "*")


def store_token(m: str, zid: str) -> str:
    return _k(m, "@stores", zid)


def stores_all(m: str) -> str:
    return _k(m, "@stores", "*")


def store_status(m: str, zid: str) -> str:
    return _k(m, "@stores", zid, "status")


def stores_status_all(m: str) -> str:
    return _k(m, "@stores", "*", "status")


def modality_of(key: str) -> str | None:
    """The modality chunk of a ``dtem/<m>/<mod>/...`` or ``dtem/<m>/@nodes/<mod>/<zid>`` key."""
    parts = key.split("/")
    if len(parts) >= 5 and parts[2] == "@nodes":
        return parts[3]
    if len(parts) >= 4:
        return parts[2]
    return None


def node_of(key: str) -> tuple[str, str] | None:
    """``(modality, zid)`` of a node's liveliness token
    ``dtem/<m>/@nodes/<mod>/<zid>``; None for any other key."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != "dtem" or parts[2] != "@nodes":
        return None
    return parts[3], parts[4]


def store_of(key: str) -> str | None:
    """The zid of a storage's liveliness token ``dtem/<m>/@stores/<zid>``; None
    for any other key."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != "dtem" or parts[2] != "@stores":
        return None
    return parts[3]


def output_of(key: str) -> tuple[str, str] | None:
    """``(modality, kind)`` of a node's key ``dtem/<m>/<mod>/<kind>`` (``samples``,
    ``events``, ``activity``, ...); None for a stored map, a token or any other key."""
    parts = key.split("/")
    if len(parts) != 4 or parts[0] != "dtem" or parts[2] == "maps" or parts[2].startswith("@"):
        return None
    return parts[2], parts[3]
