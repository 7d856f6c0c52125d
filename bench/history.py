"""Sources of earlier revisions for the benchmarks' baselines, read with ``git show``."""

from __future__ import annotations

import subprocess
import sys
import types
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def source_at(revision: str, path: str) -> str:
    """The text of ``path`` (repository-relative) at ``revision``.

    Raises:
        OSError, subprocess.CalledProcessError: git is missing, or the revision or path is not
            in this repository.
    """
    return subprocess.run(
        ["git", "show", f"{revision}:{path}"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout


def module_at(revision: str, path: str, name: str, *, numba_cache: bool = True):
    """``path`` at ``revision`` executed as a module ``name`` (registered in ``sys.modules``:
    dataclasses look their module up), or None, with a line saying why, when git cannot
    provide it. ``numba_cache=False`` compiles its kernels afresh (numba caches real files
    only)."""
    try:
        source = source_at(revision, path)
    except (OSError, subprocess.CalledProcessError) as err:
        print(f"baseline unavailable ({revision}:{path}): {err}")
        return None
    if not numba_cache:
        source = source.replace("cache=True", "cache=False")
    module = types.ModuleType(name)
    sys.modules[name] = module
    exec(compile(source, f"{revision}:{path}", "exec"), module.__dict__)
    return module
