"""Timeline marks of the browser view: where a limit came close and where the controller said so.

Tick k (0-based command index) is the command sent at t = (k + 1)·dt. A mark is a maximal
run of consecutive ticks [k0, k1] on which one condition holds; it is kept exactly (tick
resolution, not the display frame rate) as the time span [(k0 + 1)·dt, (k1 + 1)·dt].

* ``near``: the validator's ratio value/limit (:meth:`qpik.check.Report.ratio`, the larger
  over the joints) is ≥ :data:`NEAR_LIMIT` for that condition (≥ 1 is a violation, marked
  ``violated`` instead).
* ``status``: the controller's status of that tick is one of :data:`MARKED_STATUSES`.
* ``segment``: named spans given by the caller (e.g. the demo's hostile segments).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

#: a condition is marked where value/limit reaches this fraction of its limit
NEAR_LIMIT = 0.9
#: controller statuses that are marked (qpik.stream.Status values)
MARKED_STATUSES = ("limited", "unreachable", "fallback", "invalid_target")


@dataclass(frozen=True)
class Mark:
    """One span of the timeline: ``row`` (``near``, ``violated``, a status, ``segment``),
    ``label`` (condition, status or segment name), ``t0``/``t1`` (s), ``peak`` the largest
    ratio on the span (near/violated marks; NaN otherwise)."""

    row: str
    label: str
    t0: float
    t1: float
    peak: float = float("nan")

    def to_dict(self) -> dict[str, Any]:
        return {"row": self.row, "label": self.label, "t0": self.t0, "t1": self.t1,
                "peak": None if np.isnan(self.peak) else round(float(self.peak), 4)}


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs [k0, k1] (inclusive) of True in a 1-D boolean array."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(f.astype(np.int8)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def limit_marks(report: Any, near: float = NEAR_LIMIT) -> list[Mark]:
    """``near`` and ``violated`` marks of every condition of a :class:`qpik.check.Report`."""
    dt = report.dt
    out = []
    for condition in report.conditions:
        ratio = np.asarray(report.ratio(condition.name), dtype=float)
        ratio = ratio.max(axis=1) if ratio.ndim == 2 else ratio
        violated = np.asarray(report.mask(condition.name)).reshape(len(ratio), -1).any(axis=1)
        for row, flags in (("violated", violated), ("near", (ratio >= near) & ~violated)):
            for k0, k1 in runs(flags):
                out.append(Mark(row, condition.name, (k0 + 1) * dt, (k1 + 1) * dt, float(ratio[k0:k1 + 1].max())))
    return out


def status_marks(statuses: Sequence[Any], dt: float, marked: Iterable[str] = MARKED_STATUSES) -> list[Mark]:
    """One mark per run of ticks whose status (a :class:`qpik.stream.Status` or its string
    value) is in ``marked``."""
    values = np.array([str(getattr(s, "value", s)) for s in statuses])
    out = []
    for status in marked:
        for k0, k1 in runs(values == status):
            out.append(Mark(status, status, (k0 + 1) * dt, (k1 + 1) * dt))
    return out


def segment_marks(segments: Iterable[tuple[str, float, float]]) -> list[Mark]:
    """Named spans (name, t0, t1) in seconds."""
    return [Mark("segment", str(name), float(t0), float(t1)) for name, t0, t1 in segments]
