"""``dtem map ls`` / ``dtem map get``: list and fetch a mesh's maps.

``dtem map ls --mesh M`` lists the snapshots a storage keeps under
``dtem/M/maps/**`` (versions, time, size, counts) and which modalities have a
live node. ``dtem map get --mesh M MOD`` fetches the newest snapshot of
``MOD`` from the storage (``--version N``: that version; ``N <= 0`` counts back
from the newest) or, with ``--live``, the running node's map
(``dtem/M/MOD/map``), and writes it as ``--format``:

- ``dtem`` (default): the learner's snapshot bytes, as ``dtem replay
  --snapshot`` writes them and ``dtem.core.Learner.from_bytes`` reads them;
- ``graphml``: receptors, edges and cross edges for networkx, Gephi, yEd;
- ``json``: the same as JSON, with the mesh snapshot's header (landmark labels).

A missing key, an unreachable mesh and a damaged snapshot each end with one
line on stderr and a non-zero exit.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from typing import Any

from dtem.tools.meshtool import ToolError

__all__ = ["fetch_snapshot", "list_maps", "register", "render"]

FORMATS = ("dtem", "graphml", "json")


def _decode_snapshot(payload: bytes, where: str) -> Any:
    from dtem import wire as w
    from dtem.core.errors import InputError

    try:
        return w.decode(payload, (w.Snapshot,), max_size=None)
    except InputError as exc:
        raise ToolError(f"{where}: not a dtem snapshot ({exc})") from None


def list_maps(transport: Any, mesh: str, *, timeout: float = 5.0) -> list[dict[str, Any]]:
    """One entry per stored map of ``mesh``: key, modality, versions, and the newest
    snapshot's header fields. :class:`ToolError` when no storage answers."""
    import msgpack

    from dtem.mesh import keys

    sel = keys.stored_maps_all(mesh)
    if not transport.wait_queryable(sel, timeout):
        raise ToolError(
            f"no storage answers {sel} within {timeout:g} s (mesh unreachable, "
            "or no `dtem store` / zenohd storage running)"
        )
    rows: dict[str, dict[str, Any]] = {}
    for r in transport.get(sel + "?versions", timeout=timeout):
        if not r.ok:
            raise ToolError(f"storage error on {sel}: {r.payload.decode(errors='replace')}")
        try:
            versions = msgpack.unpackb(r.payload)
            if not isinstance(versions, list):
                raise TypeError("not a list")
        except Exception:  # a storage that does not list versions (zenohd): the newest only
            versions = []
        rows[r.key] = {"key": r.key, "modality": r.key.rsplit("/", 1)[-1], "versions": versions}
    for r in transport.get(sel, timeout=timeout):
        if not r.ok:
            continue
        row = rows.setdefault(
            r.key, {"key": r.key, "modality": r.key.rsplit("/", 1)[-1], "versions": []}
        )
        row["size"] = len(r.payload)
        try:
            snap = _decode_snapshot(r.payload, r.key)
        except ToolError as exc:
            row["error"] = str(exc)
            continue
        h = snap.header
        row.update(
            created=h.created,
            t=h.t,
            samples=h.samples,
            counts=dict(h.counts),
            labels=len(h.labels),
        )
    return [rows[k] for k in sorted(rows)]


def live_modalities(transport: Any, mesh: str, timeout: float = 2.0) -> set[str]:
    """Modalities with a live node (liveliness tokens ``dtem/M/@nodes/*/*``)."""
    from dtem.tools.meshtool import live_nodes

    return set(live_nodes(transport, mesh, timeout))


def fetch_snapshot(
    transport: Any,
    mesh: str,
    modality: str,
    *,
    version: int | None = None,
    live: bool = False,
    timeout: float = 5.0,
) -> tuple[Any, Any]:
    """``(dtem.wire.Snapshot, dtem.core.Learner)`` of ``modality``, from the
    storage or (``live``) the running node; :class:`ToolError` otherwise."""
    from dtem.core import Learner
    from dtem.core.errors import SnapshotError
    from dtem.mesh import keys

    keys.check_name(modality, "modality")
    if live:
        if version is not None:
            raise ToolError("--version reads the storage; --live has only the current map")
        key = keys.live_map(mesh, modality)
        selector = key
        who = f"no node of {modality!r} answers {key}"
    else:
        key = keys.stored_map(mesh, modality)
        selector = key if version is None else f"{key}?version={version}"
        who = f"no storage answers {key}"
    if not transport.wait_queryable(key, timeout):
        raise ToolError(f"{who} within {timeout:g} s (mesh unreachable, or not running)")
    replies = transport.get(selector, timeout=timeout)
    errors = [r.payload.decode(errors="replace") for r in replies if not r.ok]
    oks = [r for r in replies if r.ok]
    if not oks:
        if errors:
            raise ToolError(f"{selector}: {errors[0]}")
        if version is not None:
            raise ToolError(f"no version {version} of {key} (see `dtem map ls --mesh {mesh}`)")
        raise ToolError(f"no map at {key} (see `dtem map ls --mesh {mesh}`)")
    snap = _decode_snapshot(oks[0].payload, selector)
    try:
        lrn = Learner.from_bytes(snap.learner)
    except SnapshotError as exc:
        raise ToolError(f"{selector}: corrupt snapshot: {exc}") from None
    return snap, lrn


def render(snap: Any, lrn: Any, fmt: str) -> bytes:
    """The map in ``fmt`` (one of :data:`FORMATS`)."""
    if fmt == "dtem":
        return bytes(snap.learner)
    if fmt == "graphml":
        return str(lrn.to_graphml()).encode("utf-8")
    if fmt == "json":
        doc = dict(lrn.to_json())
        doc["header"] = snap.header.model_dump(mode="json")
        return (json.dumps(doc, indent=1) + "\n").encode("utf-8")
    raise ToolError(f"--format {fmt!r}: one of {', '.join(FORMATS)}")


def register(subparsers: Any) -> None:
    from dtem.tools.meshtool import add_mesh_args

    p: argparse.ArgumentParser = subparsers.add_parser(
        "map",
        help="list (ls) and fetch (get) the mesh's maps",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sp = p.add_subparsers(dest="map_command", metavar="ls|get", required=True)
    ls = sp.add_parser("ls", help="list the stored maps and live nodes")
    ls.add_argument("--json", action="store_true", help="print JSON")
    add_mesh_args(ls)
    ls.set_defaults(func=run_ls)
    get = sp.add_parser("get", help="fetch one modality's map")
    get.add_argument("modality", metavar="MOD", help="modality, e.g. laser_left")
    get.add_argument("--version", type=int, metavar="N", help="stored version (<= 0: back)")
    get.add_argument("--live", action="store_true", help="from the running node")
    get.add_argument("--format", choices=FORMATS, default="dtem", help="output format")
    get.add_argument("-o", "--output", metavar="FILE", help="write here (default stdout)")
    add_mesh_args(get)
    get.set_defaults(func=run_get)


def _when(created: float | None) -> str:
    if created is None:
        return "-"
    return dt.datetime.fromtimestamp(created).isoformat(sep=" ", timespec="seconds")


def run_ls(args: argparse.Namespace) -> int:
    from dtem.tools.meshtool import open_transport

    tp = open_transport(args)
    try:
        rows = list_maps(tp, args.mesh, timeout=args.timeout)
        live = live_modalities(tp, args.mesh, timeout=min(args.timeout, 2.0))
    finally:
        tp.close()
    for r in rows:
        r["live"] = r["modality"] in live
    stored = {r["modality"] for r in rows}
    only_live = sorted(live - stored)
    if args.json:
        print(json.dumps({"maps": rows, "live_without_map": only_live}, indent=2))
        return 0
    if not rows:
        print(f"no stored maps on mesh {args.mesh!r}")
    else:
        print(
            f"{'modality':<16} {'versions':>8} {'newest':<19} {'size':>9} {'samples':>8} "
            f"{'receptors':>9} {'edges':>7} {'cross':>7}  live"
        )
    for r in rows:
        c = r.get("counts", {})
        print(
            f"{r['modality']:<16} {len(r['versions']) or 1:>8} {_when(r.get('created')):<19} "
            f"{r.get('size', 0):>9} {r.get('samples', '-'):>8} {c.get('receptors', '-'):>9} "
            f"{c.get('edges', '-'):>7} {c.get('cross_edges', '-'):>7}  "
            f"{'yes' if r['live'] else 'no'}" + (f"  ({r['error']})" if "error" in r else "")
        )
    for m in only_live:
        print(f"{m:<16} (live node, nothing stored yet)")
    return 0


def run_get(args: argparse.Namespace) -> int:
    from dtem.tools.meshtool import open_transport
    from dtem.tools.replay import write_atomic

    tp = open_transport(args)
    try:
        snap, lrn = fetch_snapshot(
            tp,
            args.mesh,
            args.modality,
            version=args.version,
            live=args.live,
            timeout=args.timeout,
        )
    finally:
        tp.close()
    data = render(snap, lrn, args.format)
    if args.output:
        write_atomic(args.output, data)
        st = lrn.stats()
        print(
            f"{args.output}: {args.modality} map ({args.format}, {len(data)} bytes): "
            f"{st['receptors']} receptors, {st['edges']} edges, {st['cross_edges']} cross edges",
            file=sys.stderr,
        )
        return 0
    if args.format == "dtem" and sys.stdout.isatty():
        raise ToolError("the dtem format is binary: give -o FILE (or pipe it)")
    sys.stdout.flush()
    sys.stdout.buffer.write(data)
    sys.stdout.buffer.flush()
    return 0
