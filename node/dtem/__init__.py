"""dtem: Distributed Temporal Event Mapping.

Layers call downwards only: ``dtem.core`` (pure learner) ← ``dtem.mesh``
(Zenoh runtime) ← ``dtem.tools`` (what people run).
"""

__version__ = "0.1.0"
