"""qpik.kernel_cache: numba's disk cache must not keep a caller's stale copy of a callee."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

from qpik.kernel_cache import KERNEL_MODULES, OFFLINE_KERNEL_MODULES, cached_kernels

ROOT = Path(__file__).resolve().parent.parent


def test_every_module_with_cached_kernels_is_fingerprinted():
    decorated = set()
    for path in (ROOT / "qpik").rglob("*.py"):
        if re.search(r"^@numba\.njit\(cache=True\)", path.read_text(), flags=re.M):
            decorated.add(".".join(path.relative_to(ROOT).with_suffix("").parts))
    listed = set(KERNEL_MODULES) | set(OFFLINE_KERNEL_MODULES)
    assert decorated == listed, (f"modules with cached numba kernels not listed in qpik/kernel_cache.py: "
                                 f"{sorted(decorated - listed)}; listed without kernels: {sorted(listed - decorated)}")
    for name in KERNEL_MODULES + OFFLINE_KERNEL_MODULES:
        assert cached_kernels([importlib.import_module(name)]), name


def _run(directory: Path, refresh: bool) -> str:
    code = ("import sys; sys.path.insert(0, sys.argv[1]); "
            + ("from qpik.kernel_cache import refresh_stale_kernels; "
               "print(refresh_stale_kernels(('callee', 'caller')), end=' '); " if refresh else "")
            + "import caller; print(caller.call())")
    out = subprocess.run([sys.executable, "-c", code, str(directory)], capture_output=True, text=True, cwd=ROOT,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_changed_callee_module_recompiles_its_cached_callers(tmp_path):
    callee = tmp_path / "callee.py"
    callee.write_text("import numba\n\n@numba.njit(cache=True)\ndef value():\n    return 1\n")
    (tmp_path / "caller.py").write_text("import numba\nfrom callee import value\n\n"
                                        "@numba.njit(cache=True)\ndef call():\n    return value()\n")
    assert _run(tmp_path, refresh=True) == "True 1"  # first check: no stamp yet, flushed
    assert _run(tmp_path, refresh=True) == "False 1"  # unchanged sources: the cache is kept
    callee.write_text("import numba\n\n@numba.njit(cache=True)\ndef value():\n    return 2\n")
    assert _run(tmp_path, refresh=False) == "1", "numba itself now recompiles callers of a changed callee"
    assert _run(tmp_path, refresh=True) == "True 2"
