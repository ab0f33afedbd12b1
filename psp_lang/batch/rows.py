"""Input rows, read chunk by chunk: JSON Lines, Parquet, or any iterable of parameter dicts.

A chunk is ``chunk`` consecutive rows (the last one may be shorter); rows are numbered from 0 in input
order (blank lines of a JSON Lines file are not rows), so chunk k always holds rows [k*chunk, (k+1)*chunk)
and a resumed run cuts the input exactly as the first run did. A chunk carries its rows undecoded
(raw lines or an Arrow record batch) so that decoding runs where the chunk is scored (a Dask worker).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import diagnostics as D

ID = "id"  # the optional row identifier field (kept as a parameter too if the program declares one)
_BLOCK = 1 << 20


@dataclass
class Chunk:
    """Rows [first, first + count) of the input, undecoded: ("lines", [bytes]), ("arrow", RecordBatch) or
    ("rows", [dict])."""

    index: int
    first: int
    count: int
    kind: str
    data: Any


@dataclass
class Decoded:
    """A chunk's rows as parameter dicts (None where the row could not be read), ids, and per-row errors;
    ``strict`` marks rows whose values a stacked array could misread (JSON true/false), to be checked alone."""

    rows: list[dict[str, Any] | None]
    ids: list[str | None]
    errors: list[str | None]
    strict: list[bool]


def input_format(path: str) -> str:
    """"parquet" for .parquet/.pq, else "jsonl"."""
    return "parquet" if path.lower().endswith((".parquet", ".pq")) else "jsonl"


def check_input(path: str) -> None:
    """Before any work: the input exists and is readable (the usual read error otherwise)."""
    try:
        with open(path, "rb"):
            pass
    except OSError as e:
        raise D.CompileError([D.file_unreadable(path, str(e.strerror or e))], None) from None
    if input_format(path) == "parquet":
        import pyarrow.parquet as pq

        try:
            pq.ParquetFile(path)
        except Exception as e:  # noqa: BLE001 - pyarrow raises several kinds for a file that is not Parquet
            raise D.CompileError([D.input_error(path, D.batch_bad_parquet(str(e)))], None) from None


def count_rows(path: str) -> int:
    """The number of rows (Parquet metadata; JSON Lines: non-blank lines, counted by a block scan)."""
    if input_format(path) == "parquet":
        import pyarrow.parquet as pq

        return int(pq.ParquetFile(path).metadata.num_rows)
    n = 0
    with open(path, "rb") as f:
        for line in f:
            if line.strip():
                n += 1
    return n


def path_chunks(path: str, chunk: int) -> Iterator[Chunk]:
    """The chunks of a JSON Lines or Parquet file, streamed (one chunk in memory at a time)."""
    if input_format(path) == "parquet":
        import pyarrow.parquet as pq

        first = 0
        # pre_buffer=False: with pre-buffering, pyarrow keeps every row group it has read until the file is
        # closed (measured: +40 MB per 50,000-row group of Figure-1 rows at T = 50), so memory grew with the input
        for k, rb in enumerate(pq.ParquetFile(path, pre_buffer=False).iter_batches(batch_size=chunk)):
            yield Chunk(k, first, rb.num_rows, "arrow", rb)
            first += rb.num_rows
        return
    lines: list[bytes] = []
    k = first = 0
    with open(path, "rb", buffering=_BLOCK) as f:
        for line in f:
            if not line.strip():
                continue
            lines.append(line)
            if len(lines) == chunk:
                yield Chunk(k, first, chunk, "lines", lines)
                k, first, lines = k + 1, first + chunk, []
    if lines:
        yield Chunk(k, first, len(lines), "lines", lines)


def iter_chunks(rows: Iterable[dict[str, Any]], chunk: int) -> Iterator[Chunk]:
    """The chunks of an iterable of parameter dicts (consumed lazily)."""
    buf: list[dict[str, Any]] = []
    k = first = 0
    for r in rows:
        buf.append(r)
        if len(buf) == chunk:
            yield Chunk(k, first, chunk, "rows", buf)
            k, first, buf = k + 1, first + chunk, []
    if buf:
        yield Chunk(k, first, len(buf), "rows", buf)


def input_identity(path: str) -> dict[str, Any]:
    """What identifies the input for --resume: its absolute path, size and modification time."""
    st = os.stat(path)
    return {"path": os.path.abspath(path), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def decode(c: Chunk, params: set[str], source_name: str) -> Decoded:
    """A chunk's rows as dicts; the ``id`` field is taken out unless the program has a parameter ``id``."""
    if c.kind == "lines":
        return _decode_lines(c, params, source_name)
    if c.kind == "arrow":
        return _decode_arrow(c, params)
    rows: list[dict[str, Any] | None] = []
    ids: list[str | None] = []
    errors: list[str | None] = []
    for r in c.data:
        if not isinstance(r, dict):
            rows.append(None)
            ids.append(None)
            errors.append(D.render(D.input_error(source_name, D.batch_row_not_object()), None).rstrip())
            continue
        ids.append(None if r.get(ID) is None else str(r[ID]))
        rows.append(r if ID in params or ID not in r else {k: v for k, v in r.items() if k != ID})
        errors.append(None)
    strict = [r is not None and any(_has_bool(v) for v in r.values()) for r in rows]
    return Decoded(rows, ids, errors, strict)


def _has_bool(v: Any) -> bool:
    """Whether a Python value holds a bool (stacked with numbers, numpy would read it as 0.0/1.0)."""
    if isinstance(v, (bool, np.bool_)):
        return True
    if isinstance(v, (list, tuple)):
        return any(_has_bool(x) for x in v)
    return False


def _decode_lines(c: Chunk, params: set[str], source_name: str) -> Decoded:
    rows: list[dict[str, Any] | None] = []
    ids: list[str | None] = []
    errors: list[str | None] = []
    strict: list[bool] = []
    for i, raw in enumerate(c.data):
        err: str | None
        where = f"{source_name}: {D.batch_row_name(c.first + i)}"
        try:
            r = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as e:
            msg = D.params_invalid_json(e.msg) if isinstance(e, json.JSONDecodeError) else D.file_not_utf8()
            r, err = None, D.render(D.input_error(where, msg), None).rstrip()
        except RecursionError:
            r, err = None, D.render(D.input_error(where, D.params_too_deep(D.batch_row(), sys.getrecursionlimit())), None).rstrip()
        else:
            err = None
            if not isinstance(r, dict):
                r, err = None, D.render(D.input_error(where, D.batch_row_not_object()), None).rstrip()
        rows.append(r if r is None or ID in params or ID not in r else {k: v for k, v in r.items() if k != ID})
        ids.append(None if r is None or r.get(ID) is None else str(r[ID]))
        errors.append(err)
        strict.append(b"true" in raw or b"false" in raw)
    return Decoded(rows, ids, errors, strict)


def _decode_arrow(c: Chunk, params: set[str]) -> Decoded:
    rb = c.data
    n = rb.num_rows
    cols: dict[str, Any] = {}
    ids: list[str | None] = [None] * n
    for name, col in zip(rb.schema.names, rb.columns):
        if name == ID:
            ids = [None if v is None else str(v) for v in col.to_pylist()]
            if ID not in params:
                continue
        cols[name] = _column_values(col)
    rows: list[dict[str, Any] | None] = []
    for i in range(n):
        rows.append({k: v[i] for k, v in cols.items() if v[i] is not None})
    return Decoded(rows, ids, [None] * n, [False] * n)


def _column_values(col: Any) -> Any:
    """A column as per-row values: numpy arrays (views of one stacked array) when every row has the same
    nested list lengths and no nulls, else Python values (None for a null)."""
    import pyarrow as pa

    t = col.type
    if col.null_count == 0 and (pa.types.is_floating(t) or pa.types.is_integer(t)):
        return col.to_numpy(zero_copy_only=False)
    if col.null_count == 0 and (pa.types.is_list(t) or pa.types.is_large_list(t) or pa.types.is_fixed_size_list(t)):
        shape: list[int] = []
        arr = col
        ok = True
        while pa.types.is_list(arr.type) or pa.types.is_large_list(arr.type) or pa.types.is_fixed_size_list(arr.type):
            if arr.null_count:
                ok = False
                break
            if pa.types.is_fixed_size_list(arr.type):
                size = arr.type.list_size
            else:
                lens = np.diff(np.asarray(arr.offsets))
                if len(lens) == 0 or not np.all(lens == lens[0]):
                    ok = False
                    break
                size = int(lens[0])
            shape.append(size)
            arr = arr.flatten()
        if ok and arr.null_count == 0 and (pa.types.is_floating(arr.type) or pa.types.is_integer(arr.type)):
            return np.asarray(arr.to_numpy(zero_copy_only=False)).reshape((len(col), *shape))
    return col.to_pylist()
