"""``face-studio cache``: what the cache folder holds (``--info``), and emptying it
(``--clear``: the studio's own files only)."""

from __future__ import annotations

from pathlib import Path

from ..base.cache import CachedFile, cache_dir, cached_files, clear_cache


def info() -> tuple[Path, list[CachedFile]]:
    """The cache folder and its artifacts."""
    return cache_dir(), cached_files()


def clear() -> tuple[Path, list[Path]]:
    """Remove the studio's artifacts, locks and temporaries; the folder and anything else stay."""
    return cache_dir(), clear_cache()
