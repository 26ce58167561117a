"""The convention's bounds and the baselines' settings (``../shared/data/README.md``)."""

from __future__ import annotations

import math

__all__ = [
    "CLIP_RANGE",
    "CONFIDENCE_LEVELS",
    "LAP_TOLERANCE",
    "MAX_DISTANCE",
    "MAX_HEADING",
    "MAX_SHIFT_DEG",
    "MIN_AGE",
    "SECTORS",
    "SEQUENCE_LENGTH",
    "VERIFY_K",
]


MIN_AGE = 60.0
"""Seconds: a match must be older than this to recognise an earlier visit."""
MAX_DISTANCE = 3.0
"""Metres between two poses at the same place."""
MAX_HEADING = math.pi / 4
"""Radians between two headings at the same place."""
SECTORS = 90
CLIP_RANGE = 20.0
MAX_SHIFT_DEG = 15.0
SEQUENCE_LENGTH = 10
VERIFY_K = 5
"""Candidates the two-step baseline verifies (ALGORITHM §9: K = 5 holds most
of what K = 20 gains)."""
CONFIDENCE_LEVELS = (0.5, 0.6, 0.7, 0.8, 0.9)
"""Where ``dtem eval`` says what acting on dtem's answers above a confidence gives."""
LAP_TOLERANCE = 0.1
"""Fraction of a lap within which two sonar readings are at the same place."""
