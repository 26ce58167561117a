"""Learner parameters: the event graph (ALGORITHM §3.2), clustering (§2) and
per-modality preprocessing.

Names follow ALGORITHM.md with Greek letters spelled out (``ε`` → ``eps``,
``ω_0`` → ``omega_0``). Values marked *reconstructed* there are our choices;
changes and the measurements behind them are in ``docs/algorithm.md``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from .errors import ParamsError

__all__ = [
    "ClusteringParams",
    "ModalityParams",
    "Params",
    "PreprocessParams",
    "RecognitionParams",
    "default_modalities",
]


class _Frozen(BaseModel):
    # inf or NaN in a parameter (sigma_0 = inf, found by tools/dev/fuzz.py) makes
    # a learner whose floats are inf or NaN from its first edge on
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class PreprocessParams(_Frozen):
    """How a raw sample becomes the vector that is clustered.

    ``kind``:

    - ``"none"``: the sample as it is, divided by ``scale``.
    - ``"sectors"``: ranges clipped to ``max_range``, averaged over ``bins``
      equal sectors, divided by ``max_range``.
    - ``"quantiles"``: ranges clipped to ``max_range``, ``bins`` evenly spaced
      quantiles (rotation-invariant), divided by ``max_range``.

    ``smooth`` averages the last ``smooth`` preprocessed vectors before
    clustering (1 = off); ALGORITHM §8 lesson 3.
    """

    kind: Literal["none", "sectors", "quantiles"] = "none"
    bins: int = Field(18, ge=1, le=4096)
    max_range: float = Field(10.0, gt=0.0)
    scale: float = Field(1.0, gt=0.0)
    smooth: int = Field(1, ge=1, le=64)


class ClusteringParams(_Frozen):
    """Online growing clustering (ALGORITHM §2)."""

    radius: float = Field(0.1, gt=0.0)
    eta_w: float = Field(0.05, ge=0.0, le=1.0)
    eta_n: float = Field(0.005, ge=0.0, le=1.0)
    link_decay: float = Field(0.05, ge=0.0, le=1.0)
    link_min: float = Field(0.05, ge=0.0, le=1.0)
    hysteresis: float = Field(0.1, ge=0.0, lt=1.0)


class RecognitionParams(_Frozen):
    """Keyframes and geometric verification of a range-scan modality
    (docs/algorithm.md, change 6).

    Each receptor created from a sample keeps its scan (ranges in float16, at
    most ``max_keyframes``); after every event the candidates (the wave's
    hypotheses, the receptors of the nearest clusters, an appearance index
    over the keyframes, and the old receptors that follow the last confirmed
    place) are aligned to the current scan by a 2D scan matcher; a sample
    without an event whose scan no longer verifies the place confirmed last
    is answered the same way (a view change, change 8). A match's evidence
    loses the structure either scan holds where the other saw free space
    (change 9). Beams are
    evenly spaced from ``angle_min`` to ``angle_max`` (radians, first beam
    first); a range of ``max_range`` or more is not matched (the shared logs
    mark no return with the sensor's maximum, 50–82 m).
    """

    angle_min: float = Field(-1.5707963267948966, ge=-6.3, le=6.3)
    angle_max: float = Field(1.5707963267948966, ge=-6.3, le=6.3)
    max_range: float = Field(
        30.0, gt=0.0, description="ranges at or beyond are not matched: no return, or too far (m)"
    )
    max_keyframes: int = Field(1_000_000, ge=0, description="memory budget, in scans")
    min_age: float = Field(
        60.0,
        ge=0.0,
        description="only receptors created this many seconds before the event are "
        "revisit candidates: the robot's own recent trail is no recognition "
        "(the revisit definition of the shared data README)",
    )
    appearance: int = Field(10, ge=0, le=256, description="candidates from the appearance index")
    track: int = Field(5, ge=0, le=64, description="receptors followed after a confirmed place")
    route_weight: float = Field(
        0.3,
        ge=0.0,
        le=1.0,
        description="with no place confirmed, the old receptor made as long after the place "
        "confirmed last as has passed since is an answer this share as sure as that place "
        "(change 12); 0: off",
    )
    route_decay: float = Field(
        5.0, gt=0.0, description="a route answer's confidence falls by e every this many seconds"
    )
    cluster_members: int = Field(
        4, ge=0, le=256, description="candidates from the event's and the nearest clusters"
    )
    refine: int = Field(
        16,
        ge=0,
        le=256,
        description="candidates the full matcher verifies: all of them up to this many, "
        "else the quick matcher's best this many",
    )
    window: float = Field(
        3.0,
        ge=0.0,
        le=10.0,
        description="the scan matcher starts from the pose with most inliers with the scan "
        "moved up to this far (m, along each axis) and turned up to window_heading "
        "(change 15); 0: from the guesses (headings × shifts, sideways) instead",
    )
    window_heading: float = Field(
        0.8, ge=0.0, le=math.pi, description="the search's widest turn (radians)"
    )
    heading_step: float = Field(
        0.05, ge=0.005, le=1.0, description="the search's step between headings (radians)"
    )
    headings: tuple[float, ...] = Field(
        (0.0, -0.35, 0.35, -0.7, 0.7),
        min_length=1,
        max_length=16,
        description="the quick matcher's heading guesses (radians), and the full one's with "
        "window 0, each with every shift (change 13)",
    )
    shifts: tuple[float, ...] = Field(
        (0.0, -1.5, 1.5),
        max_length=16,
        description="with window 0, the initial forward shifts (m): a place revisited "
        "further along a corridor",
    )
    sideways: tuple[float, ...] = Field(
        (-1.5, 1.5),
        max_length=16,
        description="with window 0, the initial sideways shifts (m, left positive): a route "
        "driven again a metre or two aside (change 13)",
    )
    inlier: float = Field(0.15, gt=0.0, description="a matched point lies this close (m)")
    spacing: float = Field(0.1, gt=0.0, description="the scan is thinned to this spacing (m)")
    confirm: int = Field(
        10, ge=1, description="inliers (≈ decimetres of matched structure) that confirm a place"
    )
    free_space_margin: float | None = Field(
        0.2,
        gt=0.0,
        description="structure of one scan that the other saw through by more than this "
        "(m) counts against a match (change 9); None: free space not used",
    )
    free_space_weight: float = Field(
        3.0,
        ge=0.0,
        le=100.0,
        description="inliers a conflict costs: a decimetre seen through outweighs this many "
        "decimetres matched (change 9)",
    )
    isotropy: float = Field(
        0.15,
        ge=0.0,
        le=1.0,
        description="a match whose matched structure fixes the position less evenly than "
        "this (the smaller over the larger eigenvalue of its inliers' Σ n nᵀ: near 0 along a "
        "bare corridor) counts that much less (change 14); 0: off",
    )
    place_radius: float = Field(
        3.0, gt=0.0, description="a scan aligned further (m) from a keyframe is not at its place"
    )
    place_heading: float = Field(
        0.7853981633974483,
        gt=0.0,
        description="nor one turned further (radians) from it: a 180° laser cannot "
        "recognise a place from behind (both as the shared data README defines a place)",
    )
    calibration: tuple[float, float] | None = Field(
        (1.83, -2.08),
        description="the published confidence is σ(A·logit(c) + B) of the ranking score c, "
        "(A, B) fitted so that it is the share of such answers that are right (Platt "
        "scaling, leave one log out: change 16); None: the score itself",
    )

    @model_validator(mode="after")
    def _check(self) -> RecognitionParams:
        if self.angle_max <= self.angle_min:
            raise ValueError("angle_max must be above angle_min")
        if self.calibration is not None and not (
            all(math.isfinite(v) for v in self.calibration) and self.calibration[0] > 0.0
        ):
            raise ValueError("calibration (A, B) must be finite, A above 0 (the order is kept)")
        guesses = (("headings", self.headings, math.pi), ("shifts", self.shifts, 10.0),
                   ("sideways", self.sideways, 10.0))  # fmt: skip
        for name, values, bound in guesses:
            if not all(math.isfinite(v) and abs(v) <= bound for v in values):
                raise ValueError(f"{name} must be finite and within ±{bound:g}")
        if self.window_heading / self.heading_step > 200:
            # the search scores every heading: bounded work a match
            raise ValueError("window_heading / heading_step must be at most 200 headings a side")
        if self.window / self.spacing > 200:
            raise ValueError("window / spacing must be at most 200 steps a side")
        return self


class ModalityParams(_Frozen):
    """Everything that is specific to one sensor modality."""

    preprocess: PreprocessParams = PreprocessParams()
    clustering: ClusteringParams = ClusteringParams()
    recognition: RecognitionParams | None = Field(
        None, description="keyframes and scan verification (range scans only); None: off"
    )


def default_modalities() -> dict[str, ModalityParams]:
    """Measured defaults for the shared logs' modalities (``docs/results.md``).

    - ``laser``: the whole scan (the in-process default for laser logs);
    - ``laser_left`` / ``laser_right``: the two halves (the mesh's default);
    - ``sonar``: the 24-sonar ring (readings up to about 5 m);
    - ``motion``: the robot's forward speed and turn rate between scans.

    All are range quantiles (rotation-invariant): sector means found a new
    cluster on almost every scan and never recur on a revisit.
    """
    # whole scan: 36 quantiles smoothed over 3 scans, radius 0.089, hysteresis
    # 0.2, measured with the nearby answers (docs/results.md); the halves keep
    # the settings they were measured with (radius 0.07·√(12/18))
    half = 1.5707963267948966  # CARMEN FLASER beams span -90° … +90°
    whole = RecognitionParams(angle_min=-half, angle_max=half)
    laser_clu = ClusteringParams(radius=0.089, eta_w=0.01, eta_n=0.001, hysteresis=0.2)
    half_clu = ClusteringParams(radius=0.057, eta_w=0.01, eta_n=0.001, hysteresis=0.1)
    return {
        "laser": ModalityParams(
            preprocess=PreprocessParams(kind="quantiles", bins=36, max_range=20.0, smooth=3),
            clustering=laser_clu,
            recognition=whole,
        ),
        "laser_left": ModalityParams(  # the second half of the beams
            preprocess=PreprocessParams(kind="quantiles", bins=12, max_range=20.0, smooth=2),
            clustering=half_clu,
            recognition=RecognitionParams(angle_min=0.0, angle_max=half),
        ),
        "laser_right": ModalityParams(  # the first half
            preprocess=PreprocessParams(kind="quantiles", bins=12, max_range=20.0, smooth=2),
            clustering=half_clu,
            recognition=RecognitionParams(angle_min=-half, angle_max=0.0),
        ),
        "sonar": ModalityParams(
            preprocess=PreprocessParams(kind="quantiles", bins=12, max_range=5.0, smooth=1),
            clustering=ClusteringParams(radius=0.1, eta_w=0.01, eta_n=0.001, hysteresis=0.1),
        ),
        # forward speed and turn rate (m/s, rad/s) over 0.5: turns, straights, stops
        "motion": ModalityParams(
            preprocess=PreprocessParams(kind="none", scale=0.5, smooth=4),
            clustering=ClusteringParams(radius=0.15),
        ),
    }


class Params(_Frozen):
    """All parameters of one learner. Defaults from ALGORITHM §2 and §3.2; the
    per-modality defaults are measured on the shared logs (``docs/results.md``).

    ``modalities`` overrides ``default_modality`` per modality name; its
    default holds measured settings for ``laser``, ``laser_left``,
    ``laser_right`` and ``sonar`` (:func:`default_modalities`). Passing
    ``modalities`` here replaces that whole mapping; a file read by
    :meth:`from_file` changes only what it names.
    """

    # receptor dynamics
    c_a: float = Field(5.0, gt=0.0, description="amplification")
    eps: float = Field(0.01, ge=0.0, description="self-activation ε")
    c_r: float = Field(1.0, gt=0.0, description="firing-energy recharge per event")
    alpha_high: float = Field(0.5, gt=0.0, lt=1.0, description="recognition / firing threshold")
    alpha_low: float = Field(0.03, gt=0.0, lt=1.0, description="minimum activity to count")
    # delay edges
    omega_0: float = Field(0.7, gt=0.0, le=1.0, description="initial edge weight")
    lambda_0: float = Field(0.5, gt=0.0, le=1.0, description="initial learning rate")
    sigma_0: float = Field(1.0, gt=0.0, description="initial tolerance, fraction of δ")
    max_delay: float = Field(
        60.0, gt=0.0, description="no edge spans more seconds than this (reconstructed)"
    )
    sigma_min: float = Field(
        0.05, gt=0.0, description="absolute tolerance floor in seconds (reconstructed)"
    )
    p_max: float = Field(0.05, ge=0.0, description="finest tolerance, fraction of δ")
    c_d: float = Field(0.05, ge=0.0, le=1.0, description="prophylactic output decay")
    c_lambda: float = Field(0.1, ge=0.0, le=1.0, description="learning-rate decay")
    c_t: float = Field(0.3, ge=0.0, le=1.0, description="time-warp rate")
    omega_min: float = Field(0.05, ge=0.0, lt=1.0, description="edge removal threshold")
    # hypotheses
    m_keep: int = Field(5, ge=1, le=64, description="M: hypotheses kept")
    m_pub: int = Field(3, ge=1, le=64, description="M_pub: hypotheses published")
    # nearby answers (docs/algorithm.md): when a sample's event leaves no
    # hypothesis, answer from the receptors of the nearest other clusters
    nearby_clusters: int = Field(
        10, ge=0, le=256, description="clusters with receptors asked for a nearby answer (0: off)"
    )
    nearby_radii: float = Field(
        10.0, gt=0.0, description="nearby answers come from centres within this many radii"
    )
    nearby_damping: float = Field(2.0, ge=1.0, description="nearby answers' damping")
    # fusion
    kappa_x: float = Field(1.3, ge=0.0, description="maximal additive influence of cross edges")
    c_xd: float = Field(0.1, ge=0.0, le=1.0, description="inactive cross-edge decay")
    bundle: int = Field(3, ge=1, le=64, description="B: cross-edge bundle, lists back in time")
    cross_agreement: float = Field(
        0.25,
        ge=0.0,
        le=1.0,
        description="a receptor its own modality recognises is a new place when another "
        "modality, sure where it is, has cross edges into it and none brings this much "
        "activity (aliased here, told apart there; docs/algorithm.md change 7); 0: off",
    )
    max_modalities: int = Field(16, ge=1, le=256, description="remote modalities a node fuses")
    # anticipation
    anticipation: bool = Field(True, description="imagine missed events (ALGORITHM §4)")
    d_im: float = Field(2.0, gt=1.0, description="damping of imagined events")
    anticipation_margin: float = Field(
        2.0, ge=0.0, description="an event is missed once overdue by this many tolerances σ"
    )
    max_imagined: int = Field(
        3, ge=0, le=64, description="imagined events in a row between real events"
    )
    # per modality
    default_modality: ModalityParams = ModalityParams()
    modalities: dict[str, ModalityParams] = Field(default_factory=default_modalities)

    @model_validator(mode="after")
    def _check(self) -> Params:
        if self.m_pub > self.m_keep:
            raise ValueError("m_pub must not exceed m_keep")
        if self.alpha_low >= self.alpha_high:
            raise ValueError("alpha_low must be below alpha_high")
        if self.omega_min >= min(self.omega_0, self.alpha_high):
            # new edges start at omega_0 or at an activity above alpha_high;
            # they must never be born below the removal threshold
            raise ValueError("omega_min must be below omega_0 and alpha_high")
        return self

    def modality(self, name: str) -> ModalityParams:
        """The parameters of modality ``name`` (the default where none are set)."""
        return self.modalities.get(name, self.default_modality)

    @classmethod
    def from_file(cls, path: str | Path) -> Params:
        """Read parameters from a JSON file; raise :class:`ParamsError` if invalid.

        The file names only what it changes: each value it gives replaces the
        default's, and a modality it names keeps its other defaults (a name
        without defaults starts from ``default_modality``), so
        ``{"modalities": {"laser": {"recognition": {"confirm": 15}}}}`` changes
        one number. ``dtem params`` writes the complete set.
        """
        try:
            text = Path(path).read_text(encoding="utf-8")
            return cls.model_validate(_over_defaults(json.loads(text)))
        except ValidationError as exc:
            why = "; ".join(
                f"{'.'.join(str(p) for p in e['loc']) or 'params'}: {e['msg']}"
                for e in exc.errors()
            )
            raise ParamsError(f"{path}: {why}") from exc
        except (OSError, ValueError) as exc:
            raise ParamsError(f"{path}: {exc}") from exc


def _over_defaults(given: object) -> object:
    """``given`` (parsed JSON of :class:`Params`) laid over the defaults, key by key."""
    if not isinstance(given, dict):
        return given  # not an object: model_validate says what is wrong
    base: dict[str, Any] = Params().model_dump(mode="json")
    out = {**base, **{k: _laid_over(base.get(k), v) for k, v in given.items()}}
    named = given.get("modalities")
    if isinstance(named, dict):
        defaults: dict[str, Any] = base["modalities"]
        out["modalities"] = {
            **defaults,
            **{
                name: _laid_over(defaults.get(name, out["default_modality"]), mod)
                for name, mod in named.items()
            },
        }
    return out


def _laid_over(base: object, given: object) -> object:
    """``given`` over ``base``: objects merged key by key, anything else replaced."""
    if isinstance(base, dict) and isinstance(given, dict):
        return {**base, **{k: _laid_over(base.get(k), v) for k, v in given.items()}}
    return given
