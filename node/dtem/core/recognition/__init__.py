"""Recognition you can act on (docs/algorithm.md, change 6): keyframes, a 2D
scan matcher started by a correlative search, revisit candidates from four
sources, and a confidence that combines the match with the sequence activity."""

from .keyframes import KeyframeStore
from .matcher import Match, MatcherSettings, match_scans, scan_points, thin_points
from .recognizer import SOURCES, Candidate, Recognizer, confidence

__all__ = [
    "SOURCES",
    "Candidate",
    "KeyframeStore",
    "Match",
    "MatcherSettings",
    "Recognizer",
    "confidence",
    "match_scans",
    "scan_points",
    "thin_points",
]
