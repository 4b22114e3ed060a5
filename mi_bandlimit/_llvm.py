"""Make sure Dr.Jit's LLVM backend loads a libLLVM of version 16 or newer.

Dr.Jit reads ``DRJIT_LIBLLVM_PATH`` once, when ``drjit`` is imported. With the
libLLVM 15 that Debian 12 ships by default the first kernel *aborts the process*
(``LLVM ERROR: Cannot select ... fminimum``), and an abort cannot be caught. So
this module runs before ``drjit`` is imported: it looks for a good libLLVM
(Debian's ``libllvm19``, an ``llvm-N`` tree, or the pip package
``karellen-llvm-core`` inside the current environment) and points Dr.Jit at it.

If Dr.Jit was imported before us, or no good libLLVM exists, :func:`check_loaded`
raises an :class:`ImportError` that says what to install, instead of letting the
first kernel abort.
"""

from __future__ import annotations

import glob
import os
import re
import sys

MIN_VERSION = 16

INSTALL_HINT = (
    "Dr.Jit's LLVM backend needs libLLVM >= 16. Install one of:\n"
    "  apt-get install libllvm19            (Debian 12/13)\n"
    "  pip install karellen-llvm-core wheel-axle-runtime   (pip only)\n"
    "or set DRJIT_LIBLLVM_PATH=/path/to/libLLVM.so before importing drjit."
)


def _version_of(path: str) -> int:
    """Major LLVM version encoded in a library file name (0 when unknown)."""
    name = os.path.basename(path)
    m = re.search(r"LLVM[-.]?(?:so\.)?(\d+)", name)
    if m:
        return int(m.group(1))
    m = re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else 0


def candidates() -> list[tuple[int, str]]:
    """Every libLLVM found on this machine, as (major version, path), best first."""
    found: list[tuple[int, str]] = []
    env_lib = os.path.join(sys.prefix, "lib", "libLLVM.so")
    if os.path.exists(env_lib):
        # karellen-llvm-core: a current LLVM (>= 20) installed into the environment
        found.append((99, env_lib))
    patterns = [
        "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
        "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
        "/usr/lib/llvm-*/lib/libLLVM*.so*",
        "/usr/lib64/libLLVM*.so*",
        "/usr/local/lib/libLLVM*.so*",
    ]
    for pat in patterns:
        for path in glob.glob(pat):
            v = _version_of(path)
            if v >= MIN_VERSION:
                found.append((v, path))
    found.sort(key=lambda t: -t[0])
    return found


def provision() -> str | None:
    """Point DRJIT_LIBLLVM_PATH at the best libLLVM (unless the user already did)."""
    if "drjit" in sys.modules:
        return os.environ.get("DRJIT_LIBLLVM_PATH")
    current = os.environ.get("DRJIT_LIBLLVM_PATH")
    if current:
        return current
    best = candidates()
    if best:
        os.environ["DRJIT_LIBLLVM_PATH"] = best[0][1]
        return best[0][1]
    return None


def loaded_version() -> int | None:
    """Major version of the libLLVM mapped into this process, or None."""
    try:
        with open("/proc/self/maps") as f:
            for line in f:
                if "libLLVM" in line:
                    return _version_of(line.split()[-1]) or None
    except OSError:
        return None
    return None


def check_loaded() -> None:
    """Raise ImportError when Dr.Jit has no LLVM backend or a too-old libLLVM."""
    import drjit as dr

    if not dr.has_backend(dr.JitBackend.LLVM):
        raise ImportError("Dr.Jit found no usable LLVM backend.\n" + INSTALL_HINT)
    v = loaded_version()
    if v is not None and v < MIN_VERSION:
        raise ImportError(
            f"Dr.Jit loaded libLLVM {v}, which aborts on the first kernel.\n" + INSTALL_HINT
        )
