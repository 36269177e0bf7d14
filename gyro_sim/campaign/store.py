"""A campaign's results directory: an append-only journal and its Parquet table (pure).

``DIR/journal.jsonl`` gets one JSON line per finished point, written and
fsync'd as each batch comes back: a campaign killed with SIGKILL loses at most
the points in flight and, at worst, a half-written last line, which the next
open cuts off.  While a campaign runs only each point's id and status are held
here (the rows are on disk); ``DIR/results.parquet`` is the journal compacted
(one row per point, first record of an id wins, in point order), read back and
rewritten atomically at the end of every run; ``DIR/campaign.yaml`` is the
campaign file as given.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Callable, Dict, Iterable, Iterator, List, Mapping, Optional, Sequence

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
        #: id -> status ("ok" | "error") of every point journaled
        self.status: Dict[str, str] = {}
        for row in self._journaled(cut=True):
            self.status.setdefault(row["id"], row["status"])
        self._fh = open(self.journal, "a", encoding="utf-8")

    def _journaled(self, cut: bool = False) -> Iterator[Dict[str, Any]]:
        """The journal's rows, line by line; ``cut``: a torn last line (SIGKILL mid-write) is cut off."""
        if not self.journal.exists():
            return
        good = 0
        with open(self.journal, "rb") as fh:
            for line in fh:
                if not line.endswith(b"\n"):
                    break
                try:
                    row = json.loads(line)
                except ValueError:
                    break
                good += len(line)
                yield row
            torn = fh.tell() if cut else good
        if torn != good:
            with open(self.journal, "r+b") as fh:
                fh.truncate(good)

    def done(self) -> frozenset:
        return frozenset(self.status)

    def append(self, rows: Iterable[Mapping[str, Any]]) -> int:
        """Journal ``rows`` durably (write, flush, fsync); returns how many were new."""
        new = 0
        text = []
        for row in rows:
            if row["id"] in self.status:
                continue  # a retried task that had finished already
            self.status[row["id"]] = row["status"]
            # in the row's own key order: results.parquet's columns come out in that order
            text.append(json.dumps(row) + "\n")
            new += 1
        if text:
            self._fh.write("".join(text))
            self._fh.flush()
            os.fsync(self._fh.fileno())
        return new

    def close(self) -> None:
        self._fh.close()

    def compact(self, metadata: Mapping[str, Any], keep: Optional[Callable[[Mapping[str, Any]], bool]] = None) -> Path:
        """Write ``results.parquet`` from the journal (atomically): the first row of each id that
        ``keep`` accepts (a point of the campaign), in point order (``index``)."""
        self._fh.flush()
        rows: Dict[str, Dict[str, Any]] = {}
        for row in self._journaled():
            if row["id"] not in rows and (keep is None or keep(row)):
                rows[row["id"]] = row
        table = rows_to_table(sorted(rows.values(), key=lambda r: r["index"]), metadata)
        del rows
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
