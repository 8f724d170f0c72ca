"""JAX's persistent compilation cache for the CLI and tests (compiles once per machine)."""

from __future__ import annotations

import os
from pathlib import Path


def enable_compilation_cache(path: str | os.PathLike[str] | None = None) -> Path:
    import jax

    root = Path(
        path
        or os.environ.get("SMART_HELP_JAX_CACHE")
        or Path(os.environ.get("SMART_HELP_CACHE") or "~/.cache/smart-help-bench") / "jax"
    ).expanduser()
    root.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(root))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return root
