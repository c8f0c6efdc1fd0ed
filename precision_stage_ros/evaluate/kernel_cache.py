"""The batch kernels kept on disk, so that a sweep compiles each structure once, not on
every call (ROS-free).

numba caches only functions that live in files, and a kernel is written from the model's
blocks (:mod:`.batch`), so each one is written as a module of its own into the cache
directory (``$PRECISION_STAGE_CACHE``, else ``$XDG_CACHE_HOME/precision_stage_ros``, else
``~/.cache/precision_stage_ros``), named by the SHA-256 of its text, and imported from
there with numba's ``cache=True``: numba keeps the machine code beside it and reuses it
in the next process. The text names numba's and Python's versions, so an upgrade writes
another file; numba checks its own entries against the file and its version too.

Never trusted when it does not check:

- a module whose text no longer has the hash in its name (damaged, edited) is written
  again;
- numba's entries for it that do not load (a damaged index or object file: numba raises
  rather than recompiles) are removed and the kernel is compiled again;
- a directory that cannot be written (or read) is not an error: the kernel is compiled
  in memory, as before the cache, with a one-line warning.
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

CACHE_VARIABLE = "PRECISION_STAGE_CACHE"
PREFIX = "k_"


def cache_directory() -> Path:
    given = os.environ.get(CACHE_VARIABLE)
    if given:
        return Path(given)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "precision_stage_ros"


def _literal(value: Any) -> str:
    """``value`` as Python text that evaluates to it exactly (floats by ``repr``)."""
    import numpy as np

    def number(v: float) -> str:
        return repr(float(v)) if math.isfinite(v) else f"float({str(float(v))!r})"

    if isinstance(value, np.ndarray):
        return "np.array([" + ", ".join(number(v) for v in value) + "])"
    if isinstance(value, tuple):
        return "(" + "".join(number(v) + ", " for v in value) + ")"
    if isinstance(value, bool | int):
        return repr(value)
    if isinstance(value, float):
        return number(value)
    raise TypeError(f"no literal for a {type(value).__name__} in a kernel")


def module_text(source: str, fixed: Sequence[tuple[str, Any]]) -> str:
    """The module of one kernel: what ``run_batch`` (``source``) calls, its fixed symbols,
    and it, compiled by numba with its cache."""
    import numba

    version = sys.version_info
    lines = [
        "# A batch kernel of precision_stage_ros, written by evaluate/kernel_cache.py from the",
        f"# model's blocks: do not edit. numba {numba.__version__}, CPython "
        f"{version.major}.{version.minor}.",
        "from math import cos, isfinite, sin, tanh",
        "",
        "import numba",
        "import numpy as np",
        "",
        "",
        "# Python's round() of the encoder, as np.rint: ties to even (see batch.py).",
        "@numba.njit(cache=True)",
        "def round(value):",
        "    return np.rint(value)",
        "",
        "",
        *(f"{name} = {_literal(value)}" for name, value in fixed),
        "",
        "",
        "@numba.njit(cache=True, nogil=True)",
        source.rstrip("\n"),
        "",
    ]
    return "\n".join(lines)


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:32]


def numba_entries(path: Path) -> list[Path]:
    """numba's cache files for the module at ``path`` (its index and objects)."""
    pycache = path.parent / "__pycache__"
    return sorted(pycache.glob(f"{path.stem}.*.nb[ic]")) if pycache.is_dir() else []


def written(text: str, directory: Path | None = None) -> Path:
    """The module file of ``text`` in the cache, written (again) unless it is there and
    still has its hash; OSError when the directory cannot be used."""
    directory = cache_directory() if directory is None else directory
    path = directory / f"{PREFIX}{_digest(text)}.py"
    try:
        on_disk = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        on_disk = None
    if on_disk == text:  # its name is the text's hash: the same text is the same kernel
        return path
    # Damaged or absent: numba's entries for it are not trusted either.
    for entry in numba_entries(path):
        entry.unlink(missing_ok=True)
    directory.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    partial.write_text(text, encoding="utf-8")
    os.replace(partial, path)  # another sweep reading it sees the old file or the new
    return path


def imported(path: Path) -> Callable[..., Any]:
    """``run_batch`` of the module at ``path``, as a fresh module (numba compiles it, or
    loads it from its cache, at the first call)."""
    # Registered under its own name: numba's cached code finds its globals' module by
    # name when it is loaded again (unregistered, every load missed: "<dynamic>").
    name = f"precision_stage_ros_kernels.{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    kernel: Callable[..., Any] = module.run_batch
    return kernel


def cached(path: Path) -> bool:
    """Whether numba has entries for the module at ``path`` (so no compile is due)."""
    return any(p.suffix == ".nbi" for p in numba_entries(path))
