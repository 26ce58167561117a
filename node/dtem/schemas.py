"""The wire's former name: every name of :mod:`dtem.wire`, re-exported.

Kept so that code written against ``dtem.schemas`` goes on importing; new
code imports :mod:`dtem.wire`.
"""

from __future__ import annotations

from dtem.wire import *  # noqa: F403
from dtem.wire import __all__ as __all__
