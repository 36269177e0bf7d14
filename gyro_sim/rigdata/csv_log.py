"""A rig logger's CSV: time and the two gimbal angles, read with pyarrow's CSV reader.

What it accepts (docs/rig-data.md):

* lines that start with ``#`` are comments, blank lines are skipped; the first
  other line is the header row, which names the columns; columns other than
  the three read are ignored;
* ``columns`` says which columns are time, alpha1 and alpha2
  (``time=COL,alpha1=COL,alpha2=COL``, defaults ``time``, ``alpha1``,
  ``alpha2``); ``alpha1=-COL`` negates an encoder that counts the other way;
* time in seconds with any origin (epoch seconds too), or ISO 8601 times
  (one without an offset is UTC);
* angles in ``units`` rad (default) or deg, wrapped as encoders report them
  (brought onto the model's branch by :mod:`gyro_sim.rigdata.unwrap`);
* an empty or NaN angle cell is a missing sample, counted in ``samples_skipped``.

Anything else raises :class:`~gyro_sim.errors.RigDataError` with one line
that names the file and the line (1-based, comment lines counted) or the
column.  The only pass of our own is the one that maps file lines to rows,
for those messages; pyarrow parses.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple, Union

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from gyro_sim.errors import RigDataError

from .series import RigSeries
from .unwrap import Unwrapping, onto_branch

__all__ = ["Columns", "UNITS", "parse_columns", "read_csv_log"]

#: factor to radians of each accepted ``units``
UNITS = {"rad": 1.0, "deg": math.pi / 180.0}
_ROLES = ("time", "alpha1", "alpha2")
#: an ISO 8601 time that ends in a zone offset (``Z``, ``+01:00``, ``-0130``, ``+05``) after its clock time
_OFFSET = r"\d:\d\d(:\d\d([.,]\d*)?)?(Z|z|[+-]\d\d(:?\d\d)?)$"
#: |seconds| that fit int64 nanoseconds (about 292 years either side of the origin)
_MAX_S = 9.2e9


@dataclass(frozen=True)
class Columns:
    """Which columns hold time and the angles, and the sign each angle is read with."""

    time: str = "time"
    alpha1: str = "alpha1"
    alpha2: str = "alpha2"
    sign1: float = 1.0
    sign2: float = 1.0

    def text(self) -> str:
        neg = {1.0: "", -1.0: "-"}
        return f"time={self.time},alpha1={neg[self.sign1]}{self.alpha1},alpha2={neg[self.sign2]}{self.alpha2}"


def parse_columns(text: str) -> Columns:
    """``time=COL,alpha1=COL,alpha2=COL`` (any of them, in any order; the rest keep their defaults)."""
    given = {}
    for item in (p.strip() for p in text.split(",")):
        role, eq, col = (s.strip() for s in item.partition("="))
        if not eq or role not in _ROLES or not col.lstrip("-").strip():
            raise RigDataError(f"columns: {item!r} is not ROLE=COLUMN with ROLE one of {', '.join(_ROLES)} "
                               f"(e.g. time=t,alpha1=-outer,alpha2=inner)")
        if role in given:
            raise RigDataError(f"columns: {role} is given twice")
        given[role] = col
    if given.get("time", "").startswith("-"):
        raise RigDataError("columns: time cannot be negated (only alpha1=-COL and alpha2=-COL)")
    out = {"time": given.get("time", "time")}
    for role, sign in (("alpha1", "sign1"), ("alpha2", "sign2")):
        col = given.get(role, role)
        out[role] = col[1:].strip() if col.startswith("-") else col
        out[sign] = -1.0 if col.startswith("-") else 1.0
    return Columns(**out)


def read_csv_log(path: Union[str, Path], columns: Union[str, Columns, None] = None, units: str = "rad",
                 how: Unwrapping = Unwrapping()) -> RigSeries:
    """The gimbal angles of a rig's CSV log, on the model's branch (see the module doc)."""
    cols = parse_columns(columns) if isinstance(columns, str) else (columns or Columns())
    if units not in UNITS:
        raise RigDataError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    log = _Log(Path(path))
    names = log.names
    for role in _ROLES:
        col = getattr(cols, role)
        if col not in names:
            raise RigDataError(f"{path}: no column {col!r} ({role}) in the header (line {log.header_line}): "
                               f"its columns are {', '.join(names) or 'none'}")
        if names.count(col) > 1:
            raise RigDataError(f"{path}: column {col!r} appears twice in the header (line {log.header_line})")
    if not len(log.row_lines):
        raise RigDataError(f"{path}: no data rows after the header (line {log.header_line})")
    table = log.table([cols.time, cols.alpha1, cols.alpha2])
    stamps_ns = log.times_ns(table.column(cols.time), cols.time)
    scale = UNITS[units]
    a1 = log.angles(table.column(cols.alpha1), cols.alpha1) * (cols.sign1 * scale)
    a2 = log.angles(table.column(cols.alpha2), cols.alpha2) * (cols.sign2 * scale)
    keep = ~(np.isnan(a1) | np.isnan(a2))
    stamps_ns, lines = stamps_ns[keep], log.row_lines[keep]
    alpha1, alpha2 = onto_branch(stamps_ns.astype(np.float64) * 1e-9, a1[keep], a2[keep], how)
    return RigSeries(stamps_ns=stamps_ns, alpha1=alpha1, alpha2=alpha2, samples_skipped=int((~keep).sum()),
                     source=f"{path} ({cols.text()}, {units})", lines=lines)


class _Log:
    """One CSV file: its bytes, which file line each row came from, and its columns' values."""

    def __init__(self, path: Path):
        self.path = path
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise RigDataError(f"{path}: no such file") from None
        except OSError as exc:
            raise RigDataError(f"{path}: cannot read it: {exc.strerror or type(exc).__name__}") from None
        data = data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark, as spreadsheets write
        if not data.strip():
            raise RigDataError(f"{path}: empty file: a CSV log needs a header row and data rows")
        binary = data.find(b"\0")
        if binary < 0:
            try:
                data.decode("utf-8")
            except UnicodeDecodeError as exc:
                binary = exc.start
        if binary >= 0:
            line = data.count(b"\n", 0, binary) + 1
            raise RigDataError(f"{path}: line {line}: not text (binary content): is this a CSV log?")
        lines = data.split(b"\n")
        # the pre-pass: file lines that are rows (pyarrow skips blank lines itself, so they go here too)
        kept = [i for i, line in enumerate(lines) if line.strip() and not line.startswith(b"#")]
        if not kept:
            raise RigDataError(f"{path}: only comments: a CSV log needs a header row and data rows")
        self._lines = lines
        self._kept = kept
        self.header_line = kept[0] + 1
        #: the 1-based file line of each data row
        self.row_lines = np.asarray(kept[1:], dtype=np.int64) + 1
        self._body = b"\n".join(lines[i] for i in kept) + b"\n"
        self._raw_names = self._read(lines[kept[0]] + b"\n").column_names
        #: the header's column names, spaces around them dropped
        self.names = [n.strip() for n in self._raw_names]

    def _read(self, body: bytes, **options) -> pa.Table:
        try:
            return pacsv.read_csv(pa.BufferReader(body), **options)
        except pa.ArrowInvalid as exc:
            raise RigDataError(f"{self.path}: not a CSV pyarrow can read: {' '.join(str(exc).split())}") from None

    def table(self, wanted: List[str]) -> pa.Table:
        """The wanted columns, as text (our own conversion names the line of a bad cell)."""
        actual = [next(r for r in self._raw_names if r.strip() == w) for w in wanted]
        bad: List[Tuple[str, int, int]] = []

        def invalid(row: pacsv.InvalidRow) -> str:
            bad.append((row.text, row.expected_columns, row.actual_columns))
            return "skip"

        table = self._read(self._body, parse_options=pacsv.ParseOptions(invalid_row_handler=invalid),
                           convert_options=pacsv.ConvertOptions(include_columns=actual, strings_can_be_null=False,
                                                                column_types=dict.fromkeys(actual, pa.string())))
        if bad:
            text, expected, got = bad[0]
            line = next(i for i in self._kept[1:] if self._lines[i].rstrip(b"\r") == text.encode().rstrip(b"\r"))
            raise RigDataError(f"{self.path}: line {line + 1}: {got} fields where the header (line "
                               f"{self.header_line}) has {expected}")
        return table.rename_columns(wanted)

    def _fail(self, row: int, column: str, text: Optional[str], what: str) -> RigDataError:
        return RigDataError(f"{self.path}: line {self.row_lines[row]}: column {column!r}: {text!r} {what}")

    def angles(self, column: pa.ChunkedArray, name: str) -> np.ndarray:
        """The column's numbers, NaN where a cell is empty or NaN (a missing sample)."""
        text = pc.utf8_trim_whitespace(column)
        text = pc.if_else(pc.equal(text, ""), pa.scalar(None, pa.string()), text)
        values = self._cast(text, pa.float64(), name, "is not a number")
        out = values.to_numpy(zero_copy_only=False).astype(np.float64)
        out[pc.is_null(values).to_numpy(zero_copy_only=False)] = np.nan
        inf = np.flatnonzero(np.isinf(out))
        if len(inf):
            raise self._fail(int(inf[0]), name, text[int(inf[0])].as_py(), "is not a finite angle")
        return out

    def times_ns(self, column: pa.ChunkedArray, name: str) -> np.ndarray:
        """Seconds (any origin) or ISO 8601 times (UTC where no offset is given), as int64 ns, increasing."""
        text = pc.utf8_trim_whitespace(column)
        empty = np.flatnonzero(pc.equal(text, "").to_numpy(zero_copy_only=False))
        if len(empty):
            raise self._fail(int(empty[0]), name, "", "is empty: every row needs a time")
        first = text[0].as_py()
        if _is_number(first):
            seconds = self._cast(text, pa.float64(), name, "is not a time in seconds (the first row's is)")
            s = seconds.to_numpy(zero_copy_only=False)
            far = np.flatnonzero(~(np.abs(s) < _MAX_S))  # NaN and inf too
            if len(far):
                raise self._fail(int(far[0]), name, text[int(far[0])].as_py(), "is not a usable time in seconds")
            # whole seconds and the fraction apart: epoch seconds times 1e9 would round to 256 ns in float64
            whole = np.floor(s)
            stamps = whole.astype(np.int64) * 1_000_000_000 + np.round((s - whole) * 1e9).astype(np.int64)
        else:
            zoned = pc.match_substring_regex(text, _OFFSET).to_numpy(zero_copy_only=False)
            stamps = np.empty(len(text), dtype=np.int64)
            for mask, tz in ((zoned, "UTC"), (~zoned, None)):
                idx = np.flatnonzero(mask)
                if len(idx):
                    part = pc.take(text, pa.array(idx))
                    cast = self._cast(part, pa.timestamp("ns", tz=tz), name, "is not an ISO 8601 time "
                                      "(the first row's is)", rows=idx)
                    stamps[idx] = cast.cast(pa.int64()).to_numpy(zero_copy_only=False)
        steps = np.flatnonzero(np.diff(stamps) <= 0)
        if len(steps):
            i = int(steps[0])
            raise RigDataError(f"{self.path}: line {self.row_lines[i + 1]}: column {name!r}: time "
                               f"{text[i + 1].as_py()!r} does not come after {text[i].as_py()!r} (line "
                               f"{self.row_lines[i]}): times must increase")
        return stamps

    def _cast(self, text: pa.ChunkedArray, to: pa.DataType, name: str, what: str,
              rows: Optional[np.ndarray] = None) -> pa.ChunkedArray:
        """``text`` cast to ``to``; on failure, the error names the first cell that does not convert."""
        try:
            return pc.cast(text, to)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            pass
        flat = text.combine_chunks() if isinstance(text, pa.ChunkedArray) else text
        step = 4096
        for start in range(0, len(flat), step):  # find the chunk, then the cell (the error path only)
            chunk = flat.slice(start, step)
            try:
                pc.cast(chunk, to)
                continue
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                pass
            for j in range(len(chunk)):
                try:
                    pc.cast(chunk.slice(j, 1), to)
                except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                    row = start + j
                    raise self._fail(int(rows[row]) if rows is not None else row, name,
                                     chunk[j].as_py(), what) from None
        # pyarrow refused the whole column but no single cell: say so rather than guess a line
        raise RigDataError(f"{self.path}: column {name!r}: cannot be read as {to}")


_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$")


def _is_number(text: Optional[str]) -> bool:
    """Whether a time cell is seconds (a plain decimal number) rather than an ISO 8601 time."""
    return bool(text) and _NUMBER.match(text) is not None
