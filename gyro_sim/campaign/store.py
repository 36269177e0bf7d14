"""A campaign's results directory: an append-only journal and its Parquet table (pure).

``DIR/journal.jsonl`` gets one JSON line per finished point, written and
fsync'd as each batch comes back: a campaign killed with SIGKILL loses at most
the points in flight and, at worst, a half-written last line, which the next
open cuts off.  ``DIR/results.parquet`` is the journal compacted (one row per
point, first record of an id wins, in point order), rewritten atomically at the
end of every run; ``DIR/campaign.yaml`` is the campaign file as given.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence

from gyro_sim.errors import ParamsError

from .evaluate import flatten

__all__ = ["ResultsDir", "rows_to_table", "read_results", "JOURNAL", "RESULTS", "CAMPAIGN", "METADATA_KEY"]

JOURNAL = "journal.jsonl"
RESULTS = "results.parquet"
CAMPAIGN = "campaign.yaml"
#: key of the campaign's description in the Parquet schema's metadata
METADATA_KEY = b"gyro_sweep"
#: the columns every row starts with, in this order
LEAD_COLUMNS = ("id", "index", "status", "error", "error_where", "wall_s", "worker")


class ResultsDir:
    """One campaign's directory: refuses another campaign's, resumes its own."""

    def __init__(self, path: "str | Path", campaign_text: str):
        self.path = Path(path)
        if self.path.exists() and not self.path.is_dir():
            raise ParamsError(f"{self.path}: exists and is not a directory")
        copy = self.path / CAMPAIGN
        if copy.exists() and copy.read_text(encoding="utf-8") != campaign_text:
            raise ParamsError(f"{self.path}: holds another campaign ({CAMPAIGN} differs); choose another -o")
        self.path.mkdir(parents=True, exist_ok=True)
        if not copy.exists():
            tmp = copy.with_suffix(".tmp")
            tmp.write_text(campaign_text, encoding="utf-8")
            os.replace(tmp, copy)
        self.journal = self.path / JOURNAL
        self.rows: Dict[str, Dict[str, Any]] = {}
        self._load()
        self._fh = open(self.journal, "a", encoding="utf-8")

    def _load(self) -> None:
        """Rows already journaled; a torn last line (SIGKILL mid-write) is cut off."""
        if not self.journal.exists():
            return
        data = self.journal.read_bytes()
        good = 0
        for line in data.splitlines(keepends=True):
            if not line.endswith(b"\n"):
                break
            try:
                row = json.loads(line)
            except ValueError:
                break
            self.rows.setdefault(row["id"], row)
            good += len(line)
        if good != len(data):
            with open(self.journal, "r+b") as fh:
                fh.truncate(good)

    def done(self) -> frozenset:
        return frozenset(self.rows)

    def append(self, rows: Iterable[Mapping[str, Any]]) -> int:
        """Journal ``rows`` durably (write, flush, fsync); returns how many were new."""
        new = 0
        text = []
        for row in rows:
            if row["id"] in self.rows:
                continue  # a retried task that had finished already
            self.rows[row["id"]] = dict(row)
            text.append(json.dumps(row, sort_keys=True) + "\n")
            new += 1
        if text:
            self._fh.write("".join(text))
            self._fh.flush()
            os.fsync(self._fh.fileno())
        return new

    def close(self) -> None:
        self._fh.close()

    def compact(self, metadata: Mapping[str, Any], order: Optional[Sequence[str]] = None) -> Path:
        """Write ``results.parquet`` from the journal (atomically); ``order``: ids in point order."""
        rows = list(self.rows.values())
        if order is not None:
            rank = {pid: i for i, pid in enumerate(order)}
            rows = [r for r in rows if r["id"] in rank]
            rows.sort(key=lambda r: rank[r["id"]])
        table = rows_to_table(rows, metadata)
        import pyarrow.parquet as pq

        out = self.path / RESULTS
        tmp = out.with_suffix(".tmp")
        pq.write_table(table, tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, out)
        return out


def _row_columns(row: Mapping[str, Any]) -> Dict[str, Any]:
    out = {k: row.get(k) for k in LEAD_COLUMNS}
    for part in ("params", "summary", "theory", "sim"):
        if part in row:
            out.update(flatten(row[part], part))
    return out


def rows_to_table(rows: Sequence[Mapping[str, Any]], metadata: Mapping[str, Any]):
    """A pyarrow Table: one row per point, the union of every row's flattened columns
    (None where a row lacks one); in a column whose values do not share one type,
    every value that is not already text is stored as JSON text."""
    import pyarrow as pa

    flat = [_row_columns(r) for r in rows]
    names: List[str] = list(LEAD_COLUMNS)
    seen = set(names)
    for f in flat:
        for k in f:
            if k not in seen:
                seen.add(k)
                names.append(k)
    arrays = []
    for name in names:
        values = [f.get(name) for f in flat]
        try:
            arr = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError, TypeError, OverflowError):
            arr = pa.array([v if v is None or isinstance(v, str) else json.dumps(v) for v in values], pa.string())
        arrays.append(arr)
    schema_meta = {METADATA_KEY: json.dumps(dict(metadata)).encode()}
    return pa.Table.from_arrays(arrays, names=names).replace_schema_metadata(schema_meta)


def read_results(path: "str | Path"):
    """``(table, metadata)`` of a results directory or its results.parquet."""
    import pyarrow.parquet as pq

    path = Path(path)
    if path.is_dir():
        path = path / RESULTS
    if not path.is_file():
        raise ParamsError(f"{path}: no results table (run gyro_sweep first)")
    try:
        table = pq.read_table(path)
    except Exception as exc:  # noqa: BLE001 - pyarrow's errors have no common root
        raise ParamsError(f"{path}: not a readable Parquet table: {exc}") from None
    meta = (table.schema.metadata or {}).get(METADATA_KEY)
    return table, (json.loads(meta) if meta else {})
