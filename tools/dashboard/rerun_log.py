"""Rerun logging: the recording stream, its default blueprint, the views' scale and colours."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

__all__ = [
    "GREEN",
    "GREY",
    "MODS_COLOURS",
    "ORANGE",
    "SCALE",
    "blueprint",
    "recording",
]


SCALE = 20.0
"""Graph view units per metre of pose (the graph view draws in points)."""

GREY = (150, 150, 160)
ORANGE = (255, 140, 0)
GREEN = (40, 200, 90)
MODS_COLOURS = [(70, 130, 230), (230, 80, 80), (60, 180, 120), (200, 120, 230), (230, 190, 60)]


def blueprint(modalities: list[str]) -> Any:
    """The default layout: maps in tabs, trajectory and time series, the text log."""
    import rerun.blueprint as rrb

    graphs = [rrb.GraphView(origin=f"/{m}/graph", name=f"{m} map") for m in modalities]
    series = rrb.TimeSeriesView(
        origin="/",
        contents=[f"/{m}/activity/**" for m in modalities]
        + [f"/{m}/confidence/**" for m in modalities]
        + [f"/{m}/continuity" for m in modalities],
        name="activity, confidence & continuity",
    )
    counts = rrb.TimeSeriesView(
        origin="/", contents=[f"/{m}/counts/**" for m in modalities], name="counts"
    )
    maps: Any = rrb.Tabs(*graphs) if graphs else rrb.GraphView(origin="/", name="maps")
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                maps,
                rrb.TextLogView(origin="/log", name="landmarks & predictions"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/trajectory", name="trajectory"),
                series,
                counts,
                row_shares=[2, 1, 1],
            ),
            column_shares=[1, 1],
        ),
        collapse_panels=True,
    )


def recording(
    mesh: str,
    *,
    save: str | Path | None = None,
    grpc_url: str | None = None,
    modalities: list[str] | None = None,
) -> Any:
    """A ``rerun.RecordingStream`` for ``mesh`` writing to ``save`` and/or ``grpc_url``
    (a memory sink when neither is given)."""
    import rerun as rr

    rec = rr.RecordingStream(f"dtem-{mesh}", recording_id=f"dtem-{mesh}-{int(time.time())}")
    sinks: list[Any] = []
    if save is not None:
        sinks.append(rr.FileSink(str(save)))
    if grpc_url is not None:
        sinks.append(rr.GrpcSink(grpc_url))
    if sinks:
        rec.set_sinks(*sinks, default_blueprint=blueprint(list(modalities or [])))
    else:
        rec.memory_recording()
    return rec
