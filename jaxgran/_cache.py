"""The persistent compilation cache: JAX's, in a user cache folder, so that a second run of a
command loads its compiled programs instead of compiling them again.

JAX keys each entry by the program (its HLO), the jax/jaxlib versions, the backend and the
compile options, so an entry made by another version or another program is never used: a
stale cache is only a cache that misses. Nothing is evicted (JAX's default): its LRU eviction
scans the whole folder at every write, a cost that grows with the square of the entries
(benchmarks/README.md); the folder (a few MB per command) can be deleted at any time. numba
keeps its own cache beside the package's source (``cache=True``).

On by default in the CLI (``jaxgran figures`` included); in Python, call
:func:`enable_compilation_cache`. ``JAXGRAN_NO_CACHE=1`` turns it off, ``JAXGRAN_CACHE_DIR``
moves it (default ``$XDG_CACHE_HOME/jaxgran/jax``, i.e. ``~/.cache/jaxgran/jax``).
"""

from __future__ import annotations

import os
import sys
import tempfile

__all__ = ["cache_dir", "enable_compilation_cache"]


def cache_dir() -> str:
    """The cache folder: ``$JAXGRAN_CACHE_DIR``, else ``$XDG_CACHE_HOME/jaxgran/jax``."""
    if os.environ.get("JAXGRAN_CACHE_DIR"):
        return os.environ["JAXGRAN_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxgran", "jax")


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Keep every compiled JAX program in ``path`` (default :func:`cache_dir`) and return the
    folder; ``None`` if ``JAXGRAN_NO_CACHE`` is set or the folder cannot be written, which
    says so in one line on stderr and runs on without a cache (never a failure)."""
    import jax

    if os.environ.get("JAXGRAN_NO_CACHE", "") not in ("", "0"):
        return None
    path = os.path.abspath(path or cache_dir())
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):  # writable, not merely present
            pass
    except OSError as err:
        sys.stderr.write(
            f"jaxgran: warning: no compilation cache ({err.strerror or err}: {path}); "
            "set JAXGRAN_CACHE_DIR to a writable folder, or JAXGRAN_NO_CACHE=1\n"
        )
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    # every program, however quick to compile: the CLI's are many small ones
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
