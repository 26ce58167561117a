"""Where every field of the graph's records and scalar arrays lives.

Storage is records of fields, one 64-byte record per receptor or edge, each
on its own cache line and seen through two Fortran-order views of its
memory, float64 and int32: ``rf[RF_T, i]`` is the trigger time of receptor
``i``, ``ri[RI_CLS, i]`` its class. An event visits a few dozen receptors and
edges scattered over a big map and waits on the memory for each: a visit
costs one cache line, the fields it reads sharing one (docs/performance.md).
The indices are module constants, so numba compiles them in as literals.
"""

from __future__ import annotations

# ------------------------------------------------------------ receptors
# 8 words (64 bytes, one cache line) seen as float64 (``rf``, words 0-3) and
# as int32 (``ri``, slots 8-15): all an event reads of a receptor, as a class
# member, as an edge's source or as a hypothesis. The list tails, read only
# to append an edge, are apart (``rl``, int32, 2 × cap). A receptor's
# stimulation is its class's (``cls_s``); RF_LATE is derived.
REC_WORDS = 8  # 64-bit words per receptor record
RF_ALPHA = 0  # activity α of the receptor's last event
RF_T = 1  # trigger time t of its last event (or of the mirror's list)
RF_LATE = 2  # after this time no internal input edge reaches it (readahead.py)
RF_N = 3  # event counter n when it last fired, exact as a float below 2**53
RI_FIRST_IN = 8  # first edge of its input list, -1: none
RI_FIRST_OUT = 9  # first edge of its output list, -1: none
RI_MOD = 10  # remote modality of a mirror receptor; -1 for a local one
RI_SENSORS = 11  # 1 + the remote modalities whose cross input is above α_low
RI_CLS = 12  # its event class k (-1 for a mirror)
RI_ID = 13  # local id (dense, creation order), or the remote id of a mirror
RI_SEQ = 14  # sequence id (a run of new receptors)
RI_HASPOSE = 15  # 1 if the Learner keeps a creation pose for it
RL_IN = 0  # ``rl`` row: last edge of its input list (append point)
RL_OUT = 1  # ``rl`` row: last edge of its output list
MAX_RECORDS = 2**31  # receptors or edges: their indices are int32

# the receptor rows of the snapshot format (its version 2), in its order; its
# stimulation row is no record field (indexing with RF_S fails) but the
# receptor's class's entry of ``cls_s``
RF_S = "s"  # the stimulation row of the snapshot (see above)
SNAPSHOT_RF: tuple[int | str, ...] = (RF_ALPHA, RF_S, RF_T)
SNAPSHOT_RI = (
    ("ri", RI_CLS), ("rf", RF_N), ("ri", RI_ID), ("ri", RI_SEQ), ("ri", RI_MOD),
    ("ri", RI_FIRST_IN), ("rl", RL_IN), ("ri", RI_FIRST_OUT), ("rl", RL_OUT),
    ("ri", RI_SENSORS), ("ri", RI_HASPOSE),
)  # fmt: skip

# ---------------------------------------------------------------- edges
# 8 words (64 bytes, one cache line): float64 words (``ef``), and an int32
# view (``ei``) whose fields follow the floats. Each edge is on two doubly
# linked lists, its source's outputs and its target's inputs.
EDGE_WORDS = 8  # 64-bit words per edge record
EF_DELTA = 0  # expected delay δ from source to target
EF_SIGMA = 1  # tolerance σ of the delay
EF_OMEGA = 2  # weight ω
EF_LAM = 3  # learning rate λ
EF_TAU = 4  # time warp τ (set by its source's last event)
NEF = 5  # float fields saved
EI_SRC = 10  # source receptor, -1 for a free slot
EI_DST = 11  # target receptor
EI_NEXT_IN = 12  # next edge of the target's inputs, -1: last
EI_PREV_IN = 13  # previous edge of the target's inputs, -1: first
EI_NEXT_OUT = 14  # next edge of the source's outputs (of the free list, if free)
EI_PREV_OUT = 15  # previous edge of the source's outputs
EI_FIRST = EI_SRC  # first int field saved
NEI = 6  # int fields saved

# ---------------------------------------------------- global ints ``gs``
G_NREC = 0  # receptor records in use (local and mirrors)
G_NLOCAL = 1  # local receptors (the next local id)
G_NEDGES = 2  # internal edges
G_NCROSS = 3  # cross edges (from a mirror)
G_N = 4  # event counter n
G_L = 5  # L, the last created receptor of the current run; -1: none
G_SEQ = 6  # the last sequence id given
G_ACT_N = 7  # entries of the activity list ACT
G_DREAM_N = 8  # entries of the imagined list D
G_IMAG_ROW = 9  # events imagined since the last real one
G_NEXT_DST = 10  # receptor of the scheduled anticipated event; -1: none
G_FREE = 11  # head of the free edge slots' list; -1: none
G_HWM = 12  # edge slots ever used (the high-water mark)
G_NFREE = 13  # free edge slots below G_HWM
G_NMODS = 14  # remote modalities seen
G_MEMBERS = 15  # end of the used part of ``members``
G_FIXED = 16  # then ACT (PI_OFF_ACT), D (PI_OFF_DREAM), the bundles (PI_OFF_BUNDLE*)

# ------------------------------------------------- global floats ``gf``
GF_H = 0  # continuity H
GF_LAST_T = 1  # time of the last event, real or imagined
GF_NEXT_T = 2  # when the scheduled anticipated event is due; NaN: none
GF_NEXT_EXPECT = 3  # the time it is expected at (its imagined time)
NGF = 4  # length of ``gf``

# ------------------------------------------------ class table ``cls_tab``
CT_START = 0  # start of the class's block in ``members``
CT_COUNT = 1  # receptors in the block
CT_CAP = 2  # capacity of the block
CT_S = 3  # float64 bits: similarity s of the class's last event (``cls_s``)
CT_FIRST_CAP = 4  # capacity of a class's first block

# ------------------------------------------------- float parameters ``pf``
P_CA = 0  # c_a
P_EPS = 1  # ε
P_CR = 2  # c_r
P_AHIGH = 3  # α_high
P_ALOW = 4  # α_low
P_OMEGA0 = 5  # ω_0
P_LAMBDA0 = 6  # λ_0
P_SIGMA0 = 7  # σ_0
P_SIGMAMIN = 8  # σ_min
P_PMAX = 9  # p_max
P_CD = 10  # c_d
P_CLAMBDA = 11  # c_λ
P_CT = 12  # c_t
P_OMEGAMIN = 13  # ω_min
P_KAPPA = 14  # κ_x
P_CXD = 15  # c_xd
P_DIM = 16  # d_im, an imagined event's damping
P_MARGIN = 17  # anticipation margin, in σ
P_MAXDELAY = 18  # no edge across a longer pause
P_QSKIP = 19  # idle_input_skip(ε), derived
P_LATE = 20  # √(2·P_QSKIP)·(1 + LATE_MARGIN), derived (readahead.py)
P_AGREE = 21  # cross_agreement: a sure modality's support a recognition needs
NPF = 22  # length of ``pf``

# --------------------------------------------------- int parameters ``pi``
PI_M = 0  # M, entries kept in ACT
PI_MPUB = 1  # M_pub, entries published
PI_MAXIMAG = 2  # events imagined at most between two real ones
PI_B = 3  # B, lists kept per remote modality for the cross edges
PI_MAXMODS = 4  # remote modalities at most
PI_ANTIC = 5  # 1: anticipation on
PI_OFF_ACT = 6  # where ACT starts in ``gs`` (M entries)
PI_OFF_DREAM = 7  # where D starts (max_imagined + 1 entries)
PI_OFF_BUNDLE = 8  # the mirrors of the last B lists, B per modality
PI_OFF_BUNDLE_N = 9  # how many of them each modality has
NPI = 10  # length of ``pi``

# ------------------------------------------------ per-event output rows
# Int row: the counts, then m_pub slots for each hypothesis field H_* (so that
# Python builds a hypothesis from the row alone: on a big map, looking its id
# up in Python lists costs a cache miss per field), then 2 per imagined event
# (receptor, kept). Float row: continuity, m_pub activities, then 2 per
# imagined event (time, activity). Widths: GraphStore.out_layout.
OI_NHYP = 0  # hypotheses published
OI_CREATED = 1  # the receptor created (storage row), -1: none
OI_RECEPTORS = 2  # local receptors after the event
OI_EDGES = 3  # internal edges after the event
OI_NPRED = 4  # events imagined before it
OI_FIXED = 5  # the counts above; the H_* blocks start here
H_ROW = 0  # hypothesis field block: storage row
H_SENSORS = 1  # its RI_SENSORS
H_ID = 2  # its RI_ID
H_SEQ = 3  # its RI_SEQ
H_HASPOSE = 4  # its RI_HASPOSE
NH = 5  # hypothesis fields, each a block of m_pub slots in the int row
OF_H = 0  # continuity H after the event
OF_FIXED = 1  # the float row's fixed fields; the m_pub activities start here

# exp(-x) underflows to 0.0 beyond _EXP_ZERO, and 1 - exp(-x) rounds to 1.0
# beyond _EXP_ONE (exp(-x) < 2**-54): shortcuts that give the same floats.
_EXP_ZERO = 746.0
_EXP_ONE = 40.0
