"""Results on disk: one part file per chunk, written atomically, a manifest, and the final assembly.

Next to OUTPUT, a directory ``OUTPUT.parts`` holds ``chunk-K.parquet`` (or ``.jsonl``) for each chunk
done, each written to a temporary file and renamed into place, and ``manifest.json`` (rewritten the same
way after each part): the run's settings and, per chunk done, its row, unsafe and error counts. A crash
loses at most the chunks in flight; ``--resume`` checks the settings and skips the chunks done. When
every chunk is done the parts are joined, in chunk order, into OUTPUT (again via a temporary file),
and the directory is removed: every input row appears exactly once.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from typing import Any

from .. import diagnostics as D

MANIFEST = "manifest.json"
VERSION = 1

_FIELDS = [("row", "int64"), ("id", "string"), ("lower_bound", "float64"), ("upper_bound", "float64"),
           ("verdict", "string"), ("method", "string"), ("risk_line", "int64"), ("risk_index", "int64"),
           ("risk_context", "string"), ("risk_fail", "float64"), ("notes", "string"), ("error", "string")]
_SAMPLING = [("sample_estimate", "float64"), ("sample_low", "float64"), ("sample_high", "float64")]
_NULL_IF_NEGATIVE = ("risk_line", "risk_index")


def output_format(path: str) -> str:
    """"jsonl" for .jsonl/.json/.ndjson, else "parquet"."""
    return "jsonl" if path.lower().endswith((".jsonl", ".ndjson", ".json")) else "parquet"


def fields(sampling: bool) -> list[tuple[str, str]]:
    """The output columns and their types."""
    return _FIELDS + (_SAMPLING if sampling else [])


def to_table(cols: dict[str, Any], sampling: bool) -> Any:
    """A chunk's columns as an Arrow table (NaN bounds and negative risk fields become nulls)."""
    import numpy as np
    import pyarrow as pa

    arrays = []
    names = []
    for name, typ in fields(sampling):
        v = cols[name]
        if typ == "float64":
            a = np.asarray(v, dtype=np.float64)
            arrays.append(pa.array(a, type=pa.float64(), mask=np.isnan(a)))
        elif typ == "int64":
            a = np.asarray(v, dtype=np.int64)
            mask = a < 0 if name in _NULL_IF_NEGATIVE else None
            arrays.append(pa.array(a, type=pa.int64(), mask=mask))
        else:
            arrays.append(pa.array(list(v), type=pa.string()))
        names.append(name)
    return pa.Table.from_arrays(arrays, names=names)


def _atomic_write(path: str, write: Any) -> None:
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".pspc-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def _jsonl_bytes(table: Any) -> bytes:
    out = []
    for r in table.to_pylist():
        out.append(json.dumps({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                               for k, v in r.items()}, allow_nan=False))
    return ("\n".join(out) + "\n").encode("utf-8") if out else b""


class Store:
    """The parts directory of one output: write parts, keep the manifest, assemble the output."""

    def __init__(self, output: str, settings: dict[str, Any], resume: bool) -> None:
        self.output = output
        self.format = output_format(output)
        self.dir = output + ".parts"
        self.settings = settings
        self.done: dict[int, list[int]] = {}
        path = os.path.join(self.dir, MANIFEST)
        if os.path.isdir(self.dir):
            if not resume:
                raise D.CompileError([D.output_error(output, D.batch_parts_exist(self.dir),
                                                     D.batch_parts_exist_help())], None)
            try:
                with open(path, encoding="utf-8") as f:
                    old = json.load(f)
            except (OSError, ValueError):
                old = {"settings": settings, "done": {}}  # a crash before the first manifest: nothing done
            if old.get("settings") != settings:
                diff = sorted(k for k in set(settings) | set(old.get("settings", {}))
                              if settings.get(k) != old.get("settings", {}).get(k))
                raise D.CompileError([D.output_error(output, D.batch_resume_mismatch(diff))], None)
            self.done = {int(k): v for k, v in old.get("done", {}).items()
                         if os.path.exists(self.part_path(int(k)))}
        else:
            os.makedirs(self.dir)
            self._save()

    def part_path(self, k: int) -> str:
        """Where chunk k's part file lives."""
        return os.path.join(self.dir, f"chunk-{k:08d}.{self.format}")

    def _save(self) -> None:
        data = json.dumps({"version": VERSION, "settings": self.settings,
                           "done": {str(k): v for k, v in sorted(self.done.items())}}).encode("utf-8")
        _atomic_write(os.path.join(self.dir, MANIFEST), lambda f: f.write(data))

    def write(self, k: int, table: Any, counts: list[int]) -> None:
        """Write chunk k's part atomically, then record it in the manifest."""
        if self.format == "parquet":
            import pyarrow.parquet as pq

            _atomic_write(self.part_path(k), lambda f: pq.write_table(table, f))
        else:
            data = _jsonl_bytes(table)
            _atomic_write(self.part_path(k), lambda f: f.write(data))
        self.done[k] = counts
        self._save()

    def assemble(self, n_chunks: int, sampling: bool) -> None:
        """Join the parts 0..n_chunks-1 into the output (one part in memory at a time), then remove them."""
        missing = [k for k in range(n_chunks) if k not in self.done]
        assert not missing, missing
        if self.format == "parquet":
            import pyarrow as pa
            import pyarrow.parquet as pq

            schema = pa.schema([(n, pa.string() if t == "string" else getattr(pa, t)()) for n, t in fields(sampling)])

            def write(f: Any) -> None:
                with pq.ParquetWriter(f, schema) as w:
                    for k in range(n_chunks):
                        w.write_table(pq.read_table(self.part_path(k)).cast(schema))
        else:
            def write(f: Any) -> None:
                for k in range(n_chunks):
                    with open(self.part_path(k), "rb") as p:
                        shutil.copyfileobj(p, f)
        _atomic_write(self.output, write)
        shutil.rmtree(self.dir, ignore_errors=True)

    def totals(self) -> tuple[int, int, int]:
        """Rows, unsafe rows and error rows over the chunks done."""
        rows = sum(v[0] for v in self.done.values())
        return rows, sum(v[1] for v in self.done.values()), sum(v[2] for v in self.done.values())
