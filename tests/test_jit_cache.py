"""numba's cache of a package whose kernels inline across its modules is
dropped when any of its sources changes (dtem.core._jit.drop_stale_cache)."""

from __future__ import annotations

from pathlib import Path

from dtem.core._jit import drop_stale_cache


def test_a_changed_source_drops_the_cache_and_an_unchanged_one_keeps_it(tmp_path: Path) -> None:
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "b.py").write_text("y = 2\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    old = cache / "a.f-1.py311.nbi"
    old.write_bytes(b"stale")
    drop_stale_cache(tmp_path)  # no stamp yet: whatever is there may be stale
    assert not old.exists() and (cache / "numba-sources.sha256").exists()
    fresh = cache / "a.f-1.py311.1.nbc"
    fresh.write_bytes(b"compiled from these sources")
    drop_stale_cache(tmp_path)
    assert fresh.exists()  # nothing changed: kept
    (tmp_path / "b.py").write_text("y = 3\n")  # another module than the kernel's
    drop_stale_cache(tmp_path)
    assert not fresh.exists()
    (cache / "keep.pyc").write_bytes(b"python's own cache")
    (tmp_path / "a.py").write_text("x = 2\n")
    drop_stale_cache(tmp_path)
    assert (cache / "keep.pyc").exists()
