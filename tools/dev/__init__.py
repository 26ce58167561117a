"""Developer scripts (tools/README.md): run from a checkout as
``python tools/dev/NAME.py``, not ``dtem`` commands. A package so that the
tests import the fuzzer's properties and the results' replay from it."""
