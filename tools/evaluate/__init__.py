"""Scoring revisit recognition on the shared logs, and the two baselines.

This package implements the evaluation convention of ``../shared/data/README.md``
and is the one place where it is written down in code. ``dtem eval`` runs it.

Places and revisits
-------------------
Two scans are at the **same place** if their poses lie within 3 m and their
headings within 45° (both bounds inclusive). A scan ``i`` is a **revisit** if
some scan ``j`` of the log that is *older than 60 s* (``t_i - t_j > 60``) is at
the same place. The ground truth uses every scan of the log, whichever scans
are queried.

Queries, answers and the precision-recall curve
-----------------------------------------------
Every method answers a set of **queries** (scans) with at most one **answer**
each, carrying a **score** (higher = more confident):

- **dtem**: one query per event of the JSONL file (the scan at the event's
  time). Score: the top hypothesis' activity. Answer: that hypothesis' pose
  (the pose at which its receptor was created; where the file has no pose, the
  pose of the scan of the creating event). Creation times are not in the file:
  receptor ids are dense ``0, 1, 2, …`` in creation order and ``receptors`` is
  the count after each event, so receptor ``i`` was created at the first event
  whose (running maximum of) ``receptors`` exceeds ``i``. A receptor that
  already existed at the first event of the file is dated at that event.
  An answer whose receptor was created 60 s or less before the query is **not
  counted**: the query stays, unanswered (neither right nor wrong). An event
  without hypotheses is unanswered too.
- **baselines**: the same queries (the scans at the events' times; all scans
  with ``--all-scans``, while dtem stays scored on its events), each matched
  against every scan of the log older than 60 s.
  Score: minus the matching distance. Answer: the matched scan's pose.

An answer is **correct** if it is at the same place as the query (and the
query is a revisit, which a correct answer from the log implies).
**Positives** are the queries that are revisits, answered or not.

The curve has one point per distinct score ``τ`` (ties form one point), from
the highest down: the answered queries with score ``≥ τ`` are retrieved;
``precision = correct / retrieved``, ``recall = correct / positives``.
**AUC-PR** is the step-wise area (average precision)
``Σ_k (R_k - R_{k-1}) · P_k`` with ``R_0 = 0``; it is not extrapolated beyond
the last point, so methods that answer little lose the missing area.
**R@100P** / **R@99P** are the highest recall of a point whose precision is
1 / at least 0.99 (0 if none). With no positive at all the three are NaN.

Baselines
---------
Range-sector descriptor: ranges clipped at 20 m and averaged over
``min(90, beams)`` equal sectors of consecutive beams. Distance of a query
``a`` to a candidate ``b``: the mean absolute difference of their sectors,
minimised over bearing shifts of ``b`` by up to ±15° in whole sectors
(``floor(15° / sector width)``: ±7 sectors of 2° for a 180° laser); a shifted
laser descriptor repeats its edge sector, a ring (the sonar) wraps around.

- **nearest neighbour**: the single older scan at the smallest distance.
- **sequence (SeqSLAM-style)**: the 10 consecutive log scans ending at the
  query against the 10 consecutive scans ending at each older candidate ``j``
  (a constant-velocity diagonal of the distance matrix, no contrast
  normalisation); score = minus the mean of the 10 distances, answer = ``j``.
  Queries among the first 9 scans of the log have no answer.

The pairwise distances are a numba kernel, not numpy: the full freiburg matrix
is 11 million pairs × 15 shifts × 90 sectors; numpy broadcasting took about
25 s of one core, the kernel takes a few seconds.

Reproduction of the README's table (all scans as queries)
---------------------------------------------------------
Measured with this package, README's figures in brackets:

==============  =================================  ===================================
log             nearest neighbour AUC-PR / R@99P   sequence AUC-PR / R@99P
==============  =================================  ===================================
freiburg-079    0.186 / 0.050  (0.184 / 0.050)     0.190 / 0.028  (0.186 / 0.043)
intel           0.168 / 0.004  (0.170 / 0.004)     0.101 / 0.022  (0.102 / 0.022)
==============  =================================  ===================================

Of the variants tried (shifts of ±7 or ±8 sectors or of raw beams; shifted
edge repeated, wrapped, padded with 20 m, or compared on the overlap only;
sector means or minima; sequences backward, centred or forward, with contrast
normalisation or a shift shared by the whole sequence), this one is closest:
AUC-PR within 0.004 and three of the four R@99P exactly. The remaining gap in
freiburg's sequence R@99P (67 against ~102 correct answers before precision
drops below 99 %) hinges on the order of a handful of top-ranked answers and
would need the README author's exact code.

Sonar (no poses): laps
----------------------
The wall-following robot drives round the same room, so places are positions
along the lap. The lap period ``P`` is the lag between 60 s and a third of the
log that minimises the mean absolute difference between the readings (clipped
at 20 m) and themselves shifted by that lag: 914 rows (102 s) for the shared
file, so about six laps, not the four its source describes. Each next lap
start is the row within ±20 % of ``P`` after the previous start whose
following ``P`` readings best match the first lap's: rows 0, 900, 1824, 2794,
3634, 4542 (variants of this matching agree to about ±2 s). The **phase** of
a scan is its lap number plus its fraction of the way to the next lap start
(the last lap extrapolated with ``P``). Two scans are at the same place if
their phases differ by at most 10 % of a lap (about 10 s of driving), modulo
whole laps; heading needs no test, every lap runs the same way. Ages, queries
and the curve are as above; dtem's answer is the scan of the event that
created the receptor.

This ground truth is coarse, and it leans on the sonar readings for the lap
starts (never for a query). Laps last 840 to 970 rows, so a phase that is
linear within a lap can be several percent off; long straight walls read the
same along their length. Of the nearest neighbour's 1000 most confident
matches, 65 % lie within 5 % of a lap and 91 % within 10 %; its most confident
answers include near-identical readings judged 10 % apart (laps 2 and 3),
hence R@100P ≈ 0 there. Use the sonar figures to compare methods on that file,
not with the laser logs. On all 5456 rows (24 sectors of 15°, shifts of ±1
sector, wrapped) the nearest neighbour scores AUC-PR 0.859 and the sequence
baseline 0.840; with a 5 % tolerance 0.469 and 0.429.

Modules
-------
``convention`` the bounds and settings above; ``errors``; ``truth`` the ground
truth; ``curve`` the precision-recall curve; ``events`` the events file;
``scoring`` dtem's events scored, and the whole evaluation; ``baselines``;
``cli`` ``dtem eval``. Every public name is re-exported here.
"""

from __future__ import annotations

from .baselines import Matches, ScanVerifier, baseline_matches, baseline_scores, sector_descriptors
from .cli import register
from .convention import (
    CLIP_RANGE,
    LAP_TOLERANCE,
    MAX_DISTANCE,
    MAX_HEADING,
    MAX_SHIFT_DEG,
    MIN_AGE,
    SECTORS,
    SEQUENCE_LENGTH,
    VERIFY_K,
)
from .curve import Scores, precision_recall
from .errors import EvaluationError, EventsFormatError
from .events import Event, EventHypothesis, event_scan_indices, read_events, receptor_creation
from .scoring import Answers, Report, evaluate, event_answers, score_events
from .truth import GroundTruth, find_laps, ground_truth, same_pose, stack_ranges

__all__ = [
    "CLIP_RANGE",
    "LAP_TOLERANCE",
    "MAX_DISTANCE",
    "MAX_HEADING",
    "MAX_SHIFT_DEG",
    "MIN_AGE",
    "SECTORS",
    "SEQUENCE_LENGTH",
    "VERIFY_K",
    "Answers",
    "EvaluationError",
    "Event",
    "EventHypothesis",
    "EventsFormatError",
    "GroundTruth",
    "Matches",
    "Report",
    "ScanVerifier",
    "Scores",
    "baseline_matches",
    "baseline_scores",
    "evaluate",
    "event_answers",
    "event_scan_indices",
    "find_laps",
    "ground_truth",
    "precision_recall",
    "read_events",
    "receptor_creation",
    "register",
    "same_pose",
    "score_events",
    "sector_descriptors",
    "stack_ranges",
]
