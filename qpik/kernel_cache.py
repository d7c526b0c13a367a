"""Keep numba's on-disk kernel cache consistent across qpik's modules.

numba caches each ``@njit(cache=True)`` function keyed on a hash of *its own* source file
only. A kernel that calls kernels of other modules — the tick (:mod:`qpik.tick_kernel`)
calls the joint, Cartesian, reference, torque and QP kernels — keeps the machine code of
the callees it was compiled with after one of their files changes: a stale, silently wrong
controller. So one fingerprint of every module with cached kernels is stored beside the
cache; when it differs from the sources, every qpik kernel's cache index is flushed and
the kernels recompile on their next call.
"""

from __future__ import annotations

import hashlib
import importlib
from pathlib import Path
from types import ModuleType

from numba.core.caching import FunctionCache
from numba.core.registry import CPUDispatcher

# checked at `import qpik` (the streaming controller's kernels) ...
KERNEL_MODULES = ("qpik.geometry", "qpik.reference", "qpik.qp", "qpik.tick_kernel", "qpik.limits.kernels",
                  "qpik.limits.cartesian", "qpik.limits.torque", "qpik.collision", "qpik.scene", "qpik.limits.distance",
                  "qpik.limits.chain", "qpik.limits.stop_distance", "qpik.limits.certified_stop", "qpik.preview",
                  "qpik.joint_move")
# ... and at `import qpik.offline` (which alone pulls in CasADi); geometry is a callee of both
OFFLINE_KERNEL_MODULES = ("qpik.geometry", "qpik.offline.compliance")


def cached_kernels(modules: list[ModuleType]) -> list[CPUDispatcher]:
    """The ``cache=True`` numba functions defined in ``modules``."""
    return [v for m in modules for v in vars(m).values()
            if isinstance(v, CPUDispatcher) and v.__module__ == m.__name__ and isinstance(v._cache, FunctionCache)]


def refresh_stale_kernels(module_names: tuple[str, ...] = KERNEL_MODULES) -> bool:
    """Flush every cached kernel of ``module_names`` if any of their source files changed
    since the last check (SHA-256 over all of them, one stamp per set of modules). Returns
    whether it flushed."""
    modules = [importlib.import_module(name) for name in module_names]
    digest = hashlib.sha256(b"".join(Path(m.__file__).read_bytes() for m in modules)).hexdigest()
    kernels = cached_kernels(modules)
    if not kernels:
        return False
    set_name = hashlib.sha256(" ".join(module_names).encode()).hexdigest()[:12]
    stamp = Path(kernels[0]._cache._cache_path) / f"qpik-kernel-sources-{set_name}.sha256"
    try:
        if stamp.read_text() == digest:
            return False
    except OSError:
        pass
    for kernel in kernels:
        kernel._cache.flush()
    try:
        stamp.write_text(digest)
    except OSError:  # a read-only cache directory: numba recompiles in memory anyway
        pass
    return True
