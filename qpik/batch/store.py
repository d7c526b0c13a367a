"""The output folder of a batch: one row file per finished item, the summary, the trajectories.

Layout of ``out/``::

    rows/<key>.json           one finished item's summary row and its fingerprint
    trajectories/<key>.npz    optimised joint trajectories (optimize only; validator-accepted)
    summary.parquet           every row of the batch (when pyarrow is installed)
    summary.csv               the same as CSV

A row file is written (atomically) by the client as soon as its item's result arrives, so an
interrupted batch keeps everything finished so far. A re-run skips an item whose row file
holds the same fingerprint: the same batch settings (kind, robot, options) and the same
input (file size and modification time, or the arrays' hash) — and, for optimize, whose
trajectory file still exists. Rows of tasks that never returned (a worker died more often
than Dask retries) are not stored, so a re-run does them again.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import pandas as pd

from qpik.batch.items import Item

FINGERPRINT = "_fingerprint"


def _safe(key: str) -> str:
    return key.replace("/", "__")


def _json_value(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def _from_json(x: Any) -> Any:
    if x is None:
        return math.nan
    if x in ("inf", "-inf"):
        return math.inf if x == "inf" else -math.inf
    return x


class ResultStore:
    """Row files and summaries under ``root`` (see the module docstring)."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self.rows = self.root / "rows"
        self.rows.mkdir(parents=True, exist_ok=True)

    def row_path(self, key: str) -> Path:
        return self.rows / f"{_safe(key)}.json"

    def save(self, row: dict[str, Any], fingerprint: str) -> None:
        path = self.row_path(row["key"])
        tmp = path.with_name(f"{path.name}.tmp-{os.getpid()}")
        data = {k: _json_value(v) for k, v in row.items()}
        data[FINGERPRINT] = fingerprint
        tmp.write_text(json.dumps(data))
        os.replace(tmp, path)

    def load(self, item: Item, fingerprint: str) -> dict[str, Any] | None:
        """The stored row of ``item`` if it is still valid for ``fingerprint``, else None."""
        path = self.row_path(item.key)
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError):
            return None
        if data.pop(FINGERPRINT, None) != fingerprint:
            return None
        row = {k: (v if k in ("ok", "recommended_ok") else _from_json(v)) for k, v in data.items()}
        if row.get("output") and not os.path.exists(row["output"]):
            return None
        return row

    def write_summary(self, table: pd.DataFrame) -> list[Path]:
        """``summary.csv`` and, with pyarrow, ``summary.parquet``. Returns the files written."""
        written = [self.root / "summary.csv"]
        table.to_csv(written[0], index=False)
        try:
            import pyarrow  # noqa: F401
        except ImportError:
            return written
        written.append(self.root / "summary.parquet")
        table.to_parquet(written[1], index=False)
        return written
