"""pspc batch / psp_lang.batch: results equal single queries, bad rows become errors, runs resume, Dask agrees."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import psp_lang
from psp_lang import diagnostics as D

from .conftest import EXAMPLES

pa = pytest.importorskip("pyarrow", reason="pspc batch needs pyarrow (pip install 'psp-lang[batch]')")
pq = pytest.importorskip("pyarrow.parquet", reason="pspc batch needs pyarrow (pip install 'psp-lang[batch]')")

FIG1 = EXAMPLES / "avoid_obstacle_any.psp"
MU, SIGMA = [1.0, 0.6], [[0.04, 0.01], [0.01, 0.09]]


def fig1_rows(n: int, T: int = 10, seed: int = 0) -> list[dict[str, Any]]:
    rng = np.random.default_rng(seed)
    base = np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / 10 * 3) - 0.2], axis=1)
    return [{"id": f"traj-{k}", "x": (base + rng.normal(0, 0.3, size=(T, 2))).round(6).tolist(), "Mu": MU,
             "Sigma": SIGMA} for k in range(n)]


def write_jsonl(path: Path, rows: list[Any]) -> Path:
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in rows), encoding="utf-8")
    return path


def read_out(path: Path) -> list[dict[str, Any]]:
    if path.suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    return pq.read_table(path).to_pylist()


def without_id(r: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in r.items() if k != "id"}


def pspc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "psp_lang", *args], capture_output=True, text=True, timeout=120)


def test_results_equal_single_queries(tmp_path: Path) -> None:
    rows = fig1_rows(60, T=12, seed=1)
    out = tmp_path / "out.parquet"
    s = psp_lang.batch(FIG1, write_jsonl(tmp_path / "in.jsonl", rows), out, chunk=25)
    assert (s.rows, s.errors) == (60, 0)
    got = read_out(out)
    assert [g["row"] for g in got] == list(range(60)) and [g["id"] for g in got] == [r["id"] for r in rows]
    prog = psp_lang.load(FIG1)
    for r, g in zip(rows[::6], got[::6]):
        q = prog.query(without_id(r))
        assert abs(q.lower_bound - g["lower_bound"]) <= 1e-12 and abs(q.upper_bound - g["upper_bound"]) <= 1e-12
        assert q.lower_bound - 1e-12 <= g["lower_bound"] <= g["upper_bound"] <= q.upper_bound + 1e-12
        assert (g["verdict"], g["method"]) == (q.verdict, q.method)
        top = q.risks[0]
        assert (g["risk_line"], g["risk_context"]) == (top.line, top.context)
        assert g["risk_index"] == int(top.context.split("=")[1]) and abs(g["risk_fail"] - top.fail_upper) < 1e-12
    assert s.unsafe == sum(g["verdict"] == "unsafe" for g in got)


def test_other_examples_and_iterable_api() -> None:
    for name in ("battery_aware_flight", "sensor_failure", "avoid_car_crash"):
        p = json.loads((EXAMPLES / f"{name}.params.json").read_text())
        q = psp_lang.load(EXAMPLES / f"{name}.psp").query(p)
        res = list(psp_lang.batch(EXAMPLES / f"{name}.psp", iter([p, p, p]), chunk=2))
        assert len(res) == 3 and [r["row"] for r in res] == [0, 1, 2]
        assert all(abs(r["lower_bound"] - q.lower_bound) <= 1e-12 and abs(r["upper_bound"] - q.upper_bound) <= 1e-12
                   for r in res)


def test_bad_rows_become_errors_with_query_wording(tmp_path: Path) -> None:
    rows: list[Any] = fig1_rows(40)
    bad = {
        3: dict(rows[3], Mu=[1.0]),                                    # wrong shape
        5: {k: v for k, v in rows[5].items() if k != "Mu"},            # missing parameter
        9: dict(rows[9], Mu=[float("nan"), 0.6]),                      # NaN
        11: dict(rows[11], Mu=[True, 0.6]),                            # a bool where numbers are declared
        17: dict(rows[17], Sigma=[[-1.0, 0.0], [0.0, 1.0]]),           # an invalid covariance
        23: dict(rows[23], speed=3.0),                                 # an unknown parameter
    }
    for k, v in bad.items():
        rows[k] = v
    rows[30] = "{not json"
    rows[31] = "[1, 2]"
    rows[12] = dict(rows[12], x=rows[12]["x"][:4])                     # another shape: a good row
    inp = write_jsonl(tmp_path / "in.jsonl", [json.dumps(r).replace("NaN", "NaN") if isinstance(r, dict) else r
                                              for r in rows])
    out = tmp_path / "out.jsonl"
    s = psp_lang.batch(FIG1, inp, out, chunk=16)
    got = read_out(out)
    assert len(got) == 40 and s.errors == len(bad) + 2
    prog = psp_lang.load(FIG1)
    for k, r in bad.items():
        with pytest.raises(D.CompileError) as e:
            prog.query(without_id(r), params_name=str(inp))
        assert got[k]["error"] == e.value.render().rstrip(), k
        assert got[k]["lower_bound"] is None and got[k]["verdict"] is None
    assert "invalid JSON" in got[30]["error"] and "row 30" in got[30]["error"]
    assert got[31]["error"].endswith(D.batch_row_not_object())
    good = [k for k in range(40) if k not in bad and k not in (30, 31)]
    for k in good:
        assert got[k]["error"] is None
        q = prog.query(without_id(rows[k]))
        assert abs(got[k]["lower_bound"] - q.lower_bound) <= 1e-12


def test_parquet_input_list_columns_nulls_and_mixed_lengths(tmp_path: Path) -> None:
    rows = fig1_rows(30)
    rows[7]["x"] = rows[7]["x"][:3]
    table = pa.table({"id": [r["id"] for r in rows], "x": [r["x"] for r in rows],
                      "Mu": [None if k == 4 else r["Mu"] for k, r in enumerate(rows)],
                      "Sigma": [r["Sigma"] for r in rows]})
    inp = tmp_path / "in.parquet"
    pq.write_table(table, inp)
    out = tmp_path / "out.parquet"
    s = psp_lang.batch(FIG1, inp, out, chunk=10)
    got = read_out(out)
    assert s.rows == 30 and s.errors == 1 and "missing from the parameters" in got[4]["error"]
    ref = list(psp_lang.batch(FIG1, [without_id(r) for r in rows[:4]] + [without_id(r) for r in rows[5:]]))
    assert [g["lower_bound"] for g in got[:4] + got[5:]] == [r["lower_bound"] for r in ref]
    # the same rows from JSON Lines give the same results
    out2 = tmp_path / "out2.parquet"
    jl = [dict(r, Mu=None) if k == 4 else r for k, r in enumerate(rows)]
    for r in jl:
        if r["Mu"] is None:
            del r["Mu"]
    psp_lang.batch(FIG1, write_jsonl(tmp_path / "in.jsonl", jl), out2, chunk=10)
    a, b = read_out(out), read_out(out2)
    assert [without_id(x) | {"error": None} for x in a] == [without_id(x) | {"error": None} for x in b]


def test_interrupted_run_resumes_with_every_row_once(tmp_path: Path) -> None:
    rows = fig1_rows(130, seed=2)
    out = tmp_path / "out.parquet"

    def crashing() -> Any:
        for k, r in enumerate(rows):
            if k == 95:
                raise KeyboardInterrupt  # Ctrl-C while chunk 4 (rows 80..99) is being read
            yield r

    with pytest.raises(KeyboardInterrupt):
        psp_lang.batch(FIG1, crashing(), out, chunk=20)
    assert not out.exists()
    manifest = json.loads((tmp_path / "out.parquet.parts" / "manifest.json").read_text())
    assert sorted(manifest["done"]) == ["0", "1", "2", "3"]
    with pytest.raises(D.CompileError, match="partial results") as e:
        psp_lang.batch(FIG1, rows, out, chunk=20)
    assert "--resume" in e.value.render()
    with pytest.raises(D.CompileError, match="threshold"):
        psp_lang.batch(FIG1, rows, out, chunk=20, threshold=0.9, resume=True)
    s = psp_lang.batch(FIG1, rows, out, chunk=20, resume=True)
    assert (s.rows, s.scored) == (130, 50)
    got = read_out(out)
    assert [g["row"] for g in got] == list(range(130)) and not (tmp_path / "out.parquet.parts").exists()
    fresh = tmp_path / "fresh.parquet"
    psp_lang.batch(FIG1, rows, fresh, chunk=20)
    assert read_out(fresh) == got


def test_kill_9_then_resume(tmp_path: Path) -> None:
    rows = fig1_rows(3000, seed=3)
    inp = write_jsonl(tmp_path / "in.jsonl", rows)
    out = tmp_path / "out.jsonl"
    manifest = tmp_path / "out.jsonl.parts" / "manifest.json"
    p = subprocess.Popen([sys.executable, "-m", "psp_lang", "batch", str(FIG1), str(inp), "-o", str(out),
                          "--chunk", "100"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 100
        while p.poll() is None and time.monotonic() < deadline:
            try:
                if json.loads(manifest.read_text())["done"]:
                    break
            except (OSError, ValueError, KeyError):
                pass
            time.sleep(0.05)
        if p.poll() is None:
            os.kill(p.pid, signal.SIGKILL)
    finally:
        p.communicate(timeout=60)
    if p.returncode == -signal.SIGKILL:  # killed mid-way (not finished first): the parts are there, no output
        assert not out.exists() and manifest.exists()
    # wherever the kill landed, the resumed run's output has every row exactly once
    r = pspc("batch", str(FIG1), str(inp), "-o", str(out), "--chunk", "100", "--resume")
    assert r.returncode == 0, r.stderr
    assert "3,000 rows" in r.stderr
    got = read_out(out)
    assert [g["row"] for g in got] == list(range(3000)) and [g["id"] for g in got] == [x["id"] for x in rows]
    assert all(g["error"] is None for g in got)


def test_bad_program_fails_before_any_work(tmp_path: Path) -> None:
    prog = tmp_path / "bad.psp"
    prog.write_text("bool F(double a) {\n  return b > 0;\n}\n", encoding="utf-8")
    inp = write_jsonl(tmp_path / "in.jsonl", [{"a": 1.0}])
    out = tmp_path / "out.parquet"
    r = pspc("batch", str(prog), str(inp), "-o", str(out))
    assert r.returncode == 2 and "bad.psp:2:" in r.stderr
    assert not out.exists() and not (tmp_path / "out.parquet.parts").exists()
    r = pspc("batch", str(FIG1), str(tmp_path / "missing.jsonl"), "-o", str(out))
    assert r.returncode == 2 and not (tmp_path / "out.parquet.parts").exists()


def test_cli_writes_parquet_and_summary(tmp_path: Path) -> None:
    inp = write_jsonl(tmp_path / "in.jsonl", fig1_rows(25))
    out = tmp_path / "out.parquet"
    r = pspc("batch", str(FIG1), str(inp), "-o", str(out), "--chunk", "10", "--threshold", "0.9")
    assert r.returncode == 0, r.stderr
    assert "25 rows" in r.stderr and "errors" in r.stderr and "rows per second" in r.stderr
    got = read_out(out)
    assert len(got) == 25 and set(got[0]) >= {"id", "lower_bound", "upper_bound", "verdict", "method", "risk_line",
                                               "risk_index", "risk_fail", "error"}
    assert all(g["verdict"] == ("safe" if g["lower_bound"] >= 0.9 else "unsafe" if g["upper_bound"] < 0.9
                                else "undecided") for g in got)


def test_sampling_columns() -> None:
    rows = [without_id(r) for r in fig1_rows(3)]
    res = list(psp_lang.batch(FIG1, rows, samples=2000, seed=7))
    again = list(psp_lang.batch(FIG1, rows, samples=2000, seed=7))
    assert res == again
    for r in res:
        assert 0.0 <= r["sample_low"] <= r["sample_estimate"] <= r["sample_high"] <= 1.0
        assert r["sample_low"] <= r["upper_bound"] + 1e-9 and r["sample_high"] >= r["lower_bound"] - 1e-9


def test_arguments_are_checked() -> None:
    with pytest.raises(ValueError):
        psp_lang.batch(FIG1, [], "x.parquet", chunk=0)
    with pytest.raises(ValueError):
        psp_lang.batch(FIG1, [], "x.parquet", engine="spark")
    with pytest.raises(TypeError):
        psp_lang.batch(FIG1, {"x": 1})


def test_dask_engine_gives_the_local_results(tmp_path: Path) -> None:
    pytest.importorskip("dask", reason="the Dask engine needs dask (pip install 'psp-lang[dask]')")
    distributed = pytest.importorskip("distributed", reason="the Dask engine needs distributed")
    rows = fig1_rows(90, seed=4)
    rows[13] = dict(rows[13], Mu=[1.0])
    rows[50]["x"] = rows[50]["x"][:5]
    inp = write_jsonl(tmp_path / "in.jsonl", rows)
    local, dask_out = tmp_path / "local.parquet", tmp_path / "dask.parquet"
    psp_lang.batch(FIG1, inp, local, chunk=20)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        s = psp_lang.batch(FIG1, inp, dask_out, chunk=20, engine="dask", scheduler=cluster.scheduler_address)
    assert (s.rows, s.errors) == (90, 1)
    assert read_out(local) == read_out(dask_out)


def test_cli_dask_local_cluster(tmp_path: Path) -> None:
    pytest.importorskip("distributed", reason="the Dask engine needs dask and distributed")
    inp = write_jsonl(tmp_path / "in.jsonl", fig1_rows(40, seed=5))
    local, dask_out = tmp_path / "local.jsonl", tmp_path / "dask.jsonl"
    psp_lang.batch(FIG1, inp, local, chunk=10)
    r = pspc("batch", str(FIG1), str(inp), "-o", str(dask_out), "--chunk", "10", "--engine", "dask",
             "--workers", "2")
    assert r.returncode == 0, r.stderr
    assert local.read_text() == dask_out.read_text()
