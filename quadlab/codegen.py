"""Compile CasADi Functions to a shared library once, and load them from a disk cache after.

CasADi's code generator writes C for a set of Functions; the system C compiler turns it into a
shared library that :func:`casadi.external` loads. The library's name carries a hash of the
generated source, which encodes every sparsity pattern and constant of the Functions (so of the
NLP's structure and its model parameters): the same structure finds its library on disk and
loads it in milliseconds, a different one gets its own.

The cache directory is ``$QUADLAB_CACHE`` if set, else ``~/.cache/quadlab``. Loading a library
runs its code, so the cache is trusted only when it is the user's alone: the folder is created
for the user only (mode 0700), and a folder or a library that another user owns or can write to
is refused with a warning; the Functions are then compiled afresh into a private temporary
folder.
"""

from __future__ import annotations

import hashlib
import logging
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import casadi as ca

log = logging.getLogger(__name__)

__all__ = [
    "CompiledFunctions", "cache_dir", "compile_count", "compile_functions", "find_compiler",
    "trusted_cache_dir",
]

# -O2 with position-independent code for a shared library; no -march=native, so a cached
# library stays valid on any machine of the same architecture that shares the cache.
FLAGS: tuple[str, ...] = ("-O2", "-shared", "-fPIC")

_COMPILES = 0
_SAID: set[str] = set()


def compile_count() -> int:
    """How many libraries this process has compiled (cache hits do not count)."""
    return _COMPILES


def cache_dir() -> Path:
    """The directory of compiled libraries: ``$QUADLAB_CACHE``, else ``~/.cache/quadlab``."""
    env = os.environ.get("QUADLAB_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "quadlab"


def _untrusted(path: Path) -> str | None:
    """Why ``path`` must not be trusted (another user owns it or can write to it), or None."""
    st = path.stat()
    if st.st_uid != os.getuid():
        return f"{path} belongs to another user (uid {st.st_uid})"
    if st.st_mode & 0o022:
        return f"{path} can be written by other users (mode {oct(st.st_mode & 0o777)})"
    return None


_PRIVATE: list[Path] = []


def _private_dir() -> Path:
    """A temporary folder of this process's, for libraries the cache cannot be trusted with."""
    if not _PRIVATE:
        _PRIVATE.append(Path(tempfile.mkdtemp(prefix="quadlab-")))  # created with mode 0700
    return _PRIVATE[0]


def trusted_cache_dir() -> Path:
    """The cache folder, created for the user alone; a private temporary folder instead when
    the cache belongs to another user or others can write to it (the reason is logged)."""
    path = cache_dir()
    path.mkdir(mode=0o700, parents=True, exist_ok=True)
    reason = _untrusted(path)
    if reason is None:
        return path
    _say_once(f"refusing the compiled-code cache: {reason}; compiling into a private folder")
    return _private_dir()


def find_compiler() -> str | None:
    """The path of the system C compiler (``$CC``, then gcc, then cc), or None."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        path = shutil.which(name) if name else None
        if path:
            return path
    return None


def _say_once(message: str) -> None:
    """Log a fallback reason once per process (a loop of builds would repeat it)."""
    if message not in _SAID:
        _SAID.add(message)
        log.warning(message)


class CompiledFunctions:
    """Functions loaded from one compiled library.

    Attributes
    ----------
    functions : dict of str to casadi.Function
        The external Functions by name.
    path : pathlib.Path
        The shared library.
    compiled : bool
        True if this call compiled the library, False if it came from the cache.
    seconds : float
        Wall time of generating, hashing, compiling (if needed) and loading [s].
    """

    def __init__(self, functions: dict, path: Path, compiled: bool, seconds: float) -> None:
        self.functions, self.path, self.compiled, self.seconds = functions, path, compiled, seconds

    def __getitem__(self, name: str) -> ca.Function:
        return self.functions[name]


def generated_source(functions: Sequence[ca.Function]) -> str:
    """The C source CasADi generates for ``functions`` (one file, no main)."""
    cg = ca.CodeGenerator("quadlab_generated.c", {"with_header": False, "verbose": False})
    for f in functions:
        cg.add(f)
    return cg.dump()


def compile_functions(
    prefix: str, functions: Sequence[ca.Function], flags: Sequence[str] = FLAGS
) -> CompiledFunctions | None:
    """Compile ``functions`` into one shared library (or find it in the cache) and load them.

    Parameters
    ----------
    prefix : str
        The start of the library's file name, e.g. ``"rti"``.
    functions : sequence of casadi.Function
        Functions with distinct names; SX Functions generate the leanest code.
    flags : sequence of str
        Compiler flags; part of the cache key.

    Returns
    -------
    CompiledFunctions or None
        None when the library is not cached and no C compiler is found, or the compile failed:
        the caller keeps its interpreted Functions (the reason is logged once).
    """
    t0 = time.perf_counter()
    source = generated_source(functions)
    key = hashlib.sha256(
        "\n".join([ca.__version__, " ".join(flags), source]).encode()
    ).hexdigest()[:20]
    path = trusted_cache_dir() / f"{prefix}_{key}.so"
    if path.exists() and (reason := _untrusted(path)) is not None:
        _say_once(f"refusing the cached library: {reason}; compiling it afresh")
        path = _private_dir() / path.name
    compiled = False
    if not path.exists():
        compiler = find_compiler()
        if compiler is None:
            _say_once("no C compiler on the PATH: the NLP's functions run interpreted")
            return None
        if not _compile(compiler, source, path, flags):
            return None
        compiled = True
    loaded = {f.name(): ca.external(f.name(), str(path)) for f in functions}
    seconds = time.perf_counter() - t0
    if compiled:
        log.info("compiled %s in %.1f s", path.name, seconds)
    return CompiledFunctions(loaded, path, compiled, seconds)


def _compile(compiler: str, source: str, path: Path, flags: Sequence[str]) -> bool:
    """Compile ``source`` to ``path``; written under a temporary name and renamed, so a
    concurrent build never loads a half-written library."""
    global _COMPILES
    path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=path.parent) as tmp:
        c_file, so_file = Path(tmp) / "generated.c", Path(tmp) / path.name
        c_file.write_text(source)
        done = subprocess.run(
            [compiler, *flags, str(c_file), "-o", str(so_file), "-lm"],
            capture_output=True, text=True, check=False,
        )
        if done.returncode != 0:
            _say_once(f"compiling {path.name} failed, running interpreted: {done.stderr[:500]}")
            return False
        os.chmod(so_file, 0o700)  # the user's alone, whatever the umask
        os.replace(so_file, path)
    _COMPILES += 1
    return True
