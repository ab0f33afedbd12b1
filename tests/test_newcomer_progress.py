"""Long sampling shows progress with its rate and the time left, on stderr, only when asked (a terminal)."""

from __future__ import annotations

import json

import psp_lang.api as api

from .conftest import EXAMPLES


def test_long_sampling_reports_rate_and_time_left(capsys) -> None:  # type: ignore[no-untyped-def]
    prog = api.load(EXAMPLES / "avoid_car_crash.psp")
    params = json.loads((EXAMPLES / "avoid_car_crash.T300.json").read_text())
    prog.query(params, samples=400_000, seed=1, progress=True)
    err = capsys.readouterr().err
    assert "samples/s" in err and "s left" in err, err[-300:]
    prog.query(params, samples=400_000, seed=1, progress=False)
    assert capsys.readouterr().err == ""
