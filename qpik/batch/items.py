"""What a batch runs on: a folder, a glob, or an iterable of files or in-memory items.

Each input becomes an :class:`Item` with a ``key`` that names its results: for files the
path relative to the inputs' common folder (``sub/demo_0001.csv``), for in-memory items
``item-000012`` (their position). Keys are unique within a batch; they name the row file and
the optimised trajectory in the output folder, which is how a re-run finds what is done.
"""

from __future__ import annotations

import glob
import hashlib
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpik.errors import QpikError

#: file suffixes a folder is searched for, per kind of batch (README "File formats")
SUFFIXES = {"check": (".csv", ".npz"), "optimize": (".csv",)}


class BatchInputError(QpikError, ValueError):
    """The batch's inputs cannot be resolved: no such folder, no files, duplicate keys."""


@dataclass(frozen=True)
class Item:
    """One unit of work. ``path`` for a file; ``data`` for an in-memory item (a tuple of
    arrays, see :func:`qpik.batch.check_many` / :func:`qpik.batch.optimize_many`)."""

    key: str
    path: str | None = None
    data: Any = None

    @property
    def label(self) -> str:
        """The ``file`` column of the summary: the path as given, or the key."""
        return self.path if self.path is not None else self.key

    def fingerprint(self) -> str:
        """Changes when the input changes: size and modification time of a file, a hash of
        the arrays of an in-memory item."""
        if self.path is not None:
            try:
                st = os.stat(self.path)
            except OSError:
                return "missing"
            return f"{st.st_size}-{st.st_mtime_ns}"
        h = hashlib.sha256()
        for part in _flat(self.data):
            arr = np.ascontiguousarray(np.asarray(part, dtype=float))
            h.update(str(arr.shape).encode())
            h.update(arr.tobytes())
        return h.hexdigest()[:16]


def _flat(data: Any) -> list[Any]:
    if isinstance(data, (tuple, list)):
        return [x for part in data for x in _flat(part)]
    if hasattr(data, "__dataclass_fields__"):  # JointTrajectory
        return [getattr(data, "t"), getattr(data, "q")]
    return [data]


def resolve(inputs: Any, kind: str) -> list[Item]:
    """Items of ``inputs``: a folder (searched recursively for the kind's suffixes), a glob
    pattern, one file, or an iterable whose elements are paths or in-memory items."""
    suffixes = SUFFIXES[kind]
    if isinstance(inputs, (str, os.PathLike)):
        paths = _expand(str(inputs), suffixes)
        return _file_items(paths)
    if not isinstance(inputs, Iterable):
        raise BatchInputError(f"inputs must be a folder, a glob, a file or an iterable, got {type(inputs).__name__}")
    elements = list(inputs)
    file_positions = [k for k, e in enumerate(elements) if isinstance(e, (str, os.PathLike))]
    file_items = iter(_file_items([os.fspath(elements[k]) for k in file_positions]))
    # input order kept: files and in-memory items may be mixed
    out = [next(file_items) if isinstance(e, (str, os.PathLike)) else Item(key=f"item-{k:06d}", data=e)
           for k, e in enumerate(elements)]
    keys = [it.key for it in out]
    if len(set(keys)) != len(keys):
        dup = sorted({k for k in keys if keys.count(k) > 1})[:3]
        raise BatchInputError(f"the same input appears more than once: {dup}")
    return out


def _expand(spec: str, suffixes: tuple[str, ...]) -> list[str]:
    if os.path.isdir(spec):
        found = sorted(str(p) for p in Path(spec).rglob("*") if p.is_file() and p.suffix in suffixes)
        if not found:
            raise BatchInputError(f"{spec}: no {' or '.join(suffixes)} files in this folder")
        return found
    if glob.has_magic(spec):
        found = sorted(p for p in glob.glob(spec, recursive=True) if os.path.isfile(p))
        if not found:
            raise BatchInputError(f"{spec}: the pattern matches no file")
        return found
    if os.path.isfile(spec):
        return [spec]
    raise BatchInputError(f"{spec}: no such file or folder")


def _file_items(paths: list[str]) -> list[Item]:
    if not paths:
        return []
    absolute = [os.path.abspath(p) for p in paths]
    root = os.path.commonpath([os.path.dirname(p) for p in absolute])
    return [Item(key=os.path.relpath(a, root).replace(os.sep, "/"), path=p) for p, a in zip(paths, absolute)]
