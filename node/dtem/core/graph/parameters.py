"""The parameter vectors the kernels take, built from named fields.

Kernels read parameters by position (``pf[P_EPS]``: a load at a constant
offset); here each position is named, and a vector whose fields do not fill
its indices exactly once is refused.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..params import Params
from .activity import idle_input_skip
from .layout import (
    G_FIXED,
    NPF,
    NPI,
    P_AGREE,
    P_AHIGH,
    P_ALOW,
    P_CA,
    P_CD,
    P_CLAMBDA,
    P_CR,
    P_CT,
    P_CXD,
    P_DIM,
    P_EPS,
    P_KAPPA,
    P_LAMBDA0,
    P_LATE,
    P_MARGIN,
    P_MAXDELAY,
    P_OMEGA0,
    P_OMEGAMIN,
    P_PMAX,
    P_QSKIP,
    P_SIGMA0,
    P_SIGMAMIN,
    PI_ANTIC,
    PI_B,
    PI_M,
    PI_MAXIMAG,
    PI_MAXMODS,
    PI_MPUB,
    PI_OFF_ACT,
    PI_OFF_BUNDLE,
    PI_OFF_BUNDLE_N,
    PI_OFF_DREAM,
)
from .readahead import LATE_MARGIN


def named_vector(fields: Mapping[int, float], size: int, dtype: type[np.generic]) -> np.ndarray:
    """``fields`` (index → value) as an array of ``size``; raises ValueError
    unless they name each index exactly once (two names on one index leave
    another unnamed)."""
    if sorted(fields) != list(range(size)):
        raise ValueError(f"parameter fields {sorted(fields)} do not fill 0..{size - 1}")
    out: np.ndarray = np.empty(size, dtype=dtype)
    for i, v in fields.items():
        out[i] = v
    return out


def float_params(p: Params) -> np.ndarray:
    """``pf``: the float parameters at their ``P_*`` indices."""
    q_skip = idle_input_skip(p.eps)
    fields = {
        P_CA: p.c_a,
        P_EPS: p.eps,
        P_CR: p.c_r,
        P_AHIGH: p.alpha_high,
        P_ALOW: p.alpha_low,
        P_OMEGA0: p.omega_0,
        P_LAMBDA0: p.lambda_0,
        P_SIGMA0: p.sigma_0,
        P_SIGMAMIN: p.sigma_min,
        P_PMAX: p.p_max,
        P_CD: p.c_d,
        P_CLAMBDA: p.c_lambda,
        P_CT: p.c_t,
        P_OMEGAMIN: p.omega_min,
        P_KAPPA: p.kappa_x,
        P_CXD: p.c_xd,
        P_DIM: p.d_im,
        P_MARGIN: p.anticipation_margin,
        P_MAXDELAY: p.max_delay,
        P_QSKIP: q_skip,
        P_LATE: math.sqrt(2.0 * q_skip) * (1.0 + LATE_MARGIN),
        P_AGREE: p.cross_agreement,
    }
    return named_vector(fields, NPF, np.float64)


def int_params(p: Params) -> np.ndarray:
    """``pi``: the int parameters at their ``PI_*`` indices, with where the
    lists start in ``gs``: ACT, D, the bundles and their counts."""
    off_act = G_FIXED
    off_dream = off_act + p.m_keep
    off_bundle = off_dream + p.max_imagined + 1
    fields = {
        PI_M: p.m_keep,
        PI_MPUB: p.m_pub,
        PI_MAXIMAG: p.max_imagined,
        PI_B: p.bundle,
        PI_MAXMODS: p.max_modalities,
        PI_ANTIC: int(p.anticipation),
        PI_OFF_ACT: off_act,
        PI_OFF_DREAM: off_dream,
        PI_OFF_BUNDLE: off_bundle,
        PI_OFF_BUNDLE_N: off_bundle + p.max_modalities * p.bundle,
    }
    return named_vector(fields, NPI, np.int64)
