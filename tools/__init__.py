"""User tools of dtem (importable as ``dtem.tools``): the ``dtem`` commands
(replay, evaluation, dashboard, landmark input, map fetch, simulator, ...),
the libraries they share (``logs``, ``bags``, ``publish``, ``meshtool``) and,
in ``dev``, developer scripts; tools/README.md names each file's role. They
call ``dtem.mesh`` and ``dtem.core``, never the other way round."""
