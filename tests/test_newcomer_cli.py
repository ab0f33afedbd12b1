"""Issue 13 (a tool a newcomer can pick up): CI-friendly exits, `-` for stdin, directories, fmt width and
--diff, path typos, the planner API (batch risks, loop indices, candidate errors), the JSON result's
schema, hovers with types and shapes, and a rank-1 covariance built by numpy."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import psp_lang
from psp_lang import api
from psp_lang import diagnostics as D
from psp_lang.cli import main

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
DRIFT = """bool StaysInLane(double[] y, double drift_var, double half_width)
{
    bool ok = True;
    for (int i = 0; i < len(y); i++) {
        double err = Gaussian(0.0, (i + 1) * drift_var);
        ok = ok && (abs(y[i] + err) < half_width);
    }
    return ok;
}
"""
PARAMS = {"y": [0.0, 0.1, 0.2, 0.4, 0.6, 0.9], "drift_var": 0.02, "half_width": 1.5}  # Pr(safe) = 0.956


def _run(args: list[str], input: str | None = None):  # type: ignore[no-untyped-def]
    return CliRunner().invoke(main, args, input=input)


@pytest.fixture()
def drift(tmp_path: Path) -> tuple[Path, Path]:
    p = tmp_path / "drift.psp"
    p.write_text(DRIFT)
    q = tmp_path / "drift.params.json"
    q.write_text(json.dumps(PARAMS))
    return p, q


# --- CI-friendly exits ------------------------------------------------------------------------------------

@pytest.mark.parametrize("threshold, code", [("0.9", 0), ("0.99", 1), ("0.9562", 1)])
def test_fail_unsafe_exits_1_unless_safe(drift: tuple[Path, Path], threshold: str, code: int) -> None:
    p, q = drift
    r = _run(["query", str(p), str(q), "--no-sampling", "--threshold", threshold, "--fail-unsafe"])
    assert r.exit_code == code, r.output
    plain = _run(["query", str(p), str(q), "--no-sampling", "--threshold", threshold])
    assert plain.exit_code == 0


def test_help_says_what_each_exit_status_means() -> None:
    for args in (["--help"], ["query", "--help"], ["fmt", "--help"], ["check", "--help"], ["compile", "--help"]):
        out = " ".join(_run(args).output.split())
        assert "Exit status: 0 on success" in out and "2 for an error in the program" in out
        assert "3 for an internal error" in out
    assert "--fail-unsafe" in _run(["query", "--help"]).output
    assert "1 with --check" in " ".join(_run(["fmt", "--help"]).output.split())


# --- `-` for standard input, directories ------------------------------------------------------------------

def test_dash_reads_standard_input(drift: tuple[Path, Path]) -> None:
    _, q = drift
    r = _run(["query", "-", str(q), "--no-sampling", "--format", "json"], input=DRIFT)
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert out["program"] == "<stdin>" and out["verdict"] == "safe"
    assert _run(["check", "-"], input=DRIFT).exit_code == 0
    bad = _run(["check", "-"], input="bool f() { return x < 1.0; }")
    assert bad.exit_code == 2 and bad.stderr.startswith("<stdin>:1:")
    g = _run(["compile", "-", "--shape", "y=3"], input=DRIFT)
    assert g.exit_code == 0 and json.loads(g.stdout)["format"]
    f = _run(["fmt", "-"], input="bool f(double x){return x<1.0;}")
    assert f.exit_code == 0 and f.stdout == "bool f(double x) {\n    return x < 1.0;\n}\n"
    assert _run(["fmt", "--check", "-"], input="bool f(double x){return x<1.0;}").exit_code == 1
    assert _run(["fmt", "--check", "-"], input=f.stdout).exit_code == 0


def test_directories_stand_for_their_psp_files(tmp_path: Path) -> None:
    (tmp_path / "specs" / "sub").mkdir(parents=True)
    (tmp_path / "specs" / ".hidden").mkdir()
    (tmp_path / "specs" / "a.psp").write_text("bool f(double x){return x<1.0;}")
    (tmp_path / "specs" / "sub" / "b.psp").write_text("bool g(double x) {\n    return x > 1.0;\n}\n")
    (tmp_path / "specs" / ".hidden" / "c.psp").write_text("not a program")
    (tmp_path / "specs" / "notes.txt").write_text("not a program")
    assert _run(["check", str(tmp_path / "specs")]).exit_code == 0
    r = _run(["fmt", "--check", str(tmp_path / "specs")])
    assert r.exit_code == 1 and "a.psp" in r.stderr and "b.psp" not in r.stderr
    assert _run(["fmt", str(tmp_path / "specs")]).exit_code == 0
    assert _run(["fmt", "--check", str(tmp_path / "specs")]).exit_code == 0
    (tmp_path / "specs" / "sub" / "bad.psp").write_text("bool h( {")
    assert _run(["check", str(tmp_path / "specs")]).exit_code == 2
    (tmp_path / "empty").mkdir()
    for cmd in ("check", "fmt"):
        r = _run([cmd, str(tmp_path / "empty")])
        assert r.exit_code == 2 and "a directory with no .psp file under it" in r.stderr


# --- fmt: line width and --diff ---------------------------------------------------------------------------

@pytest.mark.parametrize("width", [80, 100, 120])
def test_fmt_keeps_lines_under_the_width_and_is_stable(width: int) -> None:
    from psp_lang import driver
    from psp_lang.editor.format import format_text

    for f in sorted(EXAMPLES.glob("*.psp")):
        src = driver.read_source(f)
        text = format_text(src, width)
        long = [ln for ln in text.splitlines() if len(ln) > width and "//" not in ln]
        assert not long, (f.name, long)
        assert format_text(driver.source_from_bytes(f.name, text.encode()), width) == text
        # nothing but whitespace changes
        assert "".join(text.split()) == "".join(src.text.split())


def test_fmt_wraps_the_nine_parameter_signature(tmp_path: Path) -> None:
    p = tmp_path / "car.psp"
    p.write_text((EXAMPLES / "avoid_car_crash.psp").read_text())
    before = p.read_text()
    r = _run(["fmt", "--diff", str(p)])
    assert r.exit_code == 0 and r.stdout.startswith(f"--- {p}\n+++ {p}\n") and p.read_text() == before
    assert _run(["fmt", "--line-length", "100", str(p)]).exit_code == 0
    lines = p.read_text().splitlines()
    assert lines[3].startswith("bool AvoidCarCrash(double[] x,") and lines[4].startswith("        double")
    assert max(map(len, lines)) <= 100
    assert _run(["fmt", "--diff", str(p)]).stdout == ""
    assert _run(["fmt", "--line-length", "10", str(p)]).exit_code == 2


# --- file paths ------------------------------------------------------------------------------------------

def test_a_typo_in_a_path_says_no_such_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "p.json").write_text("{}")
    for name in ("typo.psp", "typo"):
        r = _run(["query", name, "p.json", "--no-sampling"])
        assert r.exit_code == 2 and f"{name}: error: cannot read the file" in r.stderr
    for arg in ("typo.psp", "typo", Path("typo"), "specs/typo"):
        with pytest.raises(D.CompileError, match="cannot read the file"):
            psp_lang.load(arg)
    assert psp_lang.load(source="bool f() { return True; }").query({}).lower_bound == 1.0
    assert psp_lang.load("bool f() { return True; }").query({}).lower_bound == 1.0
    with pytest.raises(TypeError):
        psp_lang.load("a.psp", source="bool f() { return True; }")


# --- planner API and the JSON result ----------------------------------------------------------------------

def test_batch_items_carry_the_riskiest_steps_like_query() -> None:
    prog = psp_lang.load(source=DRIFT)
    one = prog.query(PARAMS)
    batch = prog.query_batch([PARAMS, dict(PARAMS, y=np.array(PARAMS["y"]) * 1.3)])
    assert batch[0].risks and [str(r) for r in batch[0].risks] == [str(r) for r in one.risks]
    assert batch[0].risks[0].loop == {"i": 5} and one.risks[0].loop == {"i": 5}
    assert isinstance(batch[-1].risks[0].loop["i"], int) and batch[-1].program == "<string>"
    assert [r.verdict for r in batch] == list(batch.verdict)
    with pytest.raises(IndexError):
        batch[2]


def test_batch_errors_name_the_candidate() -> None:
    prog = psp_lang.load(source=DRIFT)
    bad = dict(PARAMS, drift_var=float("nan"))
    with pytest.raises(D.CompileError) as e:
        prog.query_batch([PARAMS, PARAMS, PARAMS, bad])
    assert str(e.value).startswith("candidate 3: ") and e.value.candidate == 3  # type: ignore[attr-defined]
    with pytest.raises(D.CompileError) as e:
        prog.query_batch([PARAMS, {"y": PARAMS["y"]}])
    assert str(e.value).startswith("candidate 1: ") and "in candidate 1 of the batch" in e.value.render()
    for t in (1.5, -0.1, float("nan")):
        with pytest.raises(ValueError, match="threshold"):
            prog.query_batch([PARAMS], threshold=t)


def test_json_result_matches_its_schema(drift: tuple[Path, Path]) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    from importlib import resources

    schema = json.loads(resources.files("psp_lang.ir").joinpath("query_result.schema.json").read_text())
    p, q = drift
    for extra in (["--no-sampling"], ["--samples", "200"]):
        r = _run(["query", str(p), str(q), "--format", "json", "--explain", *extra])
        out = json.loads(r.stdout)
        jsonschema.validate(out, schema)
        assert out["schema_version"] == api.SCHEMA_VERSION == 1 and out["program"] == str(p)
        assert out["risks"][0]["loop"] == {"i": 5} and out["components"][0]["loop"] == {"i": 5}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(dict(out, verdict="maybe"), schema)


def test_a_rank_one_covariance_from_numpy_is_bounded() -> None:
    p = json.loads((EXAMPLES / "avoid_obstacle.params.json").read_text())
    p["Sigma"] = np.outer([0.3, 0.2], [0.3, 0.2])  # determinant ~1e-18, not exactly 0
    r = psp_lang.load(EXAMPLES / "avoid_obstacle.psp").query(p, samples=2000, seed=1)
    assert 0.0 <= r.lower_bound <= r.upper_bound <= 1.0 and not r.disagreement


# --- hovers -----------------------------------------------------------------------------------------------

def test_hover_shows_compiled_types_and_parameter_file_lengths(tmp_path: Path) -> None:
    from psp_lang.editor import lsp
    from psp_lang.editor.hover import hover_at

    for name in ("avoid_obstacle", "avoid_car_crash"):
        (tmp_path / f"{name}.psp").write_text((EXAMPLES / f"{name}.psp").read_text())
        (tmp_path / f"{name}.params.json").write_text((EXAMPLES / f"{name}.params.json").read_text())

    def hover(name: str, needle: str, skip: int = 0) -> str:
        path = tmp_path / f"{name}.psp"
        text = path.read_text()
        doc = lsp._Doc(path.as_uri(), text)
        assert doc.index is not None
        got = hover_at(doc.index, doc.info, text.index(needle) + skip, doc.types, doc.shapes, doc.shapes_from,
                       doc.shapes_function)
        assert got is not None
        return got[0]

    w = hover("avoid_obstacle", "w = Gaussian")
    assert "double[2] w" in w and "inferred" not in w
    x = hover("avoid_obstacle", " x,", 1)
    assert "double[10, 2] x" in x and "`double[10, 2]` in avoid_obstacle.params.json" in x
    xd = hover("avoid_car_crash", "Xdistance =")
    assert "double Xdistance" in xd and "inferred from" not in xd
    t = hover("avoid_car_crash", "double[] t", 9)
    assert "double[] t" in t and "`double[10]` in avoid_car_crash.params.json" in t
    # a helper's parameter of the same name is not the entry's: no lengths for it
    helper = "double Gap(double[] x)\n{\n    return x[0];\n}\n\n"
    (tmp_path / "avoid_obstacle.psp").write_text(helper + (EXAMPLES / "avoid_obstacle.psp").read_text())
    h = hover("avoid_obstacle", "double[] x", 9)
    assert "double[] x" in h and "params.json" not in h
