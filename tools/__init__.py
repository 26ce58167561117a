"""User tools of dtem (importable as ``dtem.tools``): replay, evaluation,
dashboard, landmark input, map fetch, simulator. They call ``dtem.mesh`` and
``dtem.core``, never the other way round."""
