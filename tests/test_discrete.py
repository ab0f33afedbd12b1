"""Exact discrete propagation (inference/discrete.py): brute-force enumeration of generated programs,
closed forms, speed on programs that read a value twice per step, and the table limit."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import psp_lang.api as api

from .conftest import EXAMPLES, ROOT

DATA = Path(__file__).resolve().parent / "data" / "discrete"
PHI = stats.norm.cdf
POIS_MAX = 16  # counts enumerated by the brute force (rates <= 0.8: the tail beyond is below 1e-16)


def run(name: str, params: dict | str) -> api.QueryResult:  # type: ignore[type-arg]
    p = json.loads((DATA / params).read_text()) if isinstance(params, str) else params
    return api.load(DATA / f"{name}.psp").query(p)


def assert_tight(r: api.QueryResult, truth: float, tol: float = 1e-12) -> None:
    assert r.lower_bound <= truth + 1e-15 and truth - 1e-15 <= r.upper_bound, (r.lower_bound, truth, r.upper_bound)
    assert r.upper_bound - r.lower_bound < tol, (r.lower_bound, r.upper_bound, r.method, r.notes)


# --- brute force on generated programs -------------------------------------------------------------

class Gen:
    """A random straight-line program over Bernoulli and Poisson draws, as PSP text and as an evaluator on
    numpy grids (one axis per draw), so the brute force enumerates every draw exactly."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.lines: list[str] = []
        self.stmts: list[tuple] = []  # type: ignore[type-arg]
        self.bools = ["flag"]
        self.ints: list[str] = []
        self.npois = 0

    def pick(self, xs: list) -> object:  # type: ignore[type-arg]
        return xs[int(self.rng.integers(len(xs)))]

    def int_expr(self, d: int) -> tuple:  # type: ignore[type-arg]
        r = self.rng.random()
        if d == 0 or r < 0.3 or not self.ints:
            return ("var", self.pick(self.ints)) if self.ints and r < 0.7 else ("const", int(self.rng.integers(0, 4)))
        k = self.pick(["add", "sub", "mulc", "minc"])
        if k in ("add", "sub"):
            return (k, self.int_expr(d - 1), self.int_expr(d - 1))
        return (k, self.int_expr(d - 1), int(self.rng.integers(1, 4)))

    def bool_expr(self, d: int) -> tuple:  # type: ignore[type-arg]
        r = self.rng.random()
        if d == 0 or r < 0.25:
            if self.ints and r < 0.1:
                return (self.pick(["lt", "le", "eq", "ne"]), self.int_expr(1), self.int_expr(1))
            return ("var", self.pick(self.bools))
        k = self.pick(["and", "or", "not", "eqb", "cmp"])
        if k == "not":
            return ("not", self.bool_expr(d - 1))
        if k == "cmp" and self.ints:
            return (self.pick(["lt", "le", "eq", "ne"]), self.int_expr(2), self.int_expr(2))
        k = "and" if k == "cmp" else k
        return (k, self.bool_expr(d - 1), self.bool_expr(d - 1))

    def program(self) -> str:
        nb = int(self.rng.integers(1, 3))
        for i in range(nb):
            self.lines.append(f"bool s{i} = {'True' if self.rng.random() < 0.5 else 'False'};")
            self.stmts.append(("set", f"s{i}", ("const_b", self.lines[-1].endswith("True;"))))
            self.bools.append(f"s{i}")
        if self.rng.random() < 0.5:
            self.lines.append("int m = 1;")
            self.stmts.append(("set", "m", ("const", 1)))
            self.ints.append("m")
        draws = 0
        for t in range(int(self.rng.integers(2, 5))):
            if draws < 8:
                p = round(float(self.rng.uniform(0.05, 0.95)), 2)
                counts = [v for v in self.ints if v.startswith("x")]
                if counts and self.rng.random() < 0.4:  # a hierarchical p: it depends on a count
                    v = self.pick(counts)
                    self.lines.append(f"bool c{t} ~ Bernoulli(0.1 + 0.2 * min({v}, 3));")
                    self.stmts.append(("bern", f"c{t}", ("pvar", v)))
                else:
                    self.lines.append(f"bool c{t} ~ Bernoulli({p});")
                    self.stmts.append(("bern", f"c{t}", ("p", p)))
                self.bools.append(f"c{t}")
                draws += 1
            if self.npois < 2 and self.rng.random() < 0.45:
                lam = round(float(self.rng.uniform(0.1, 0.8)), 2)
                self.lines.append(f"int x{t} ~ Poisson({lam});")
                self.stmts.append(("pois", f"x{t}", lam))
                self.ints.append(f"x{t}")
                self.npois += 1
            for v in list(self.bools[1:]):
                if v.startswith("s") and self.rng.random() < 0.8:
                    e = self.bool_expr(3)
                    self.lines.append(f"{v} = {self.psp(e)};")
                    self.stmts.append(("set", v, e))
            if "m" in self.ints and self.rng.random() < 0.7:
                e = self.int_expr(2)
                self.lines.append(f"m = {self.psp(e)};")
                self.stmts.append(("set", "m", e))
        shape = self.rng.random()
        parts = [self.bool_expr(3) for _ in range(int(self.rng.integers(1, 4)))]
        op = "and" if shape < 0.5 else "or"
        out = parts[0]
        for p in parts[1:]:
            out = (op, out, p)
        self.out = out
        body = "\n  ".join(self.lines)
        return f"bool F(bool flag)\n{{\n  {body}\n  return {self.psp(out)};\n}}\n"

    def psp(self, e: tuple) -> str:  # type: ignore[type-arg]
        k = e[0]
        sym = {"and": "&&", "or": "||", "eqb": "==", "lt": "<", "le": "<=", "eq": "==", "ne": "!=", "add": "+",
               "sub": "-"}
        if k == "var":
            return str(e[1])
        if k == "const":
            return str(e[1])
        if k == "not":
            return f"!({self.psp(e[1])})"
        if k == "mulc":
            return f"({self.psp(e[1])} * {e[2]})"
        if k == "minc":
            return f"min({self.psp(e[1])}, {e[2]})"
        return f"({self.psp(e[1])} {sym[k]} {self.psp(e[2])})"

    def ev(self, e: tuple, env: dict) -> np.ndarray:  # type: ignore[type-arg]
        k = e[0]
        if k == "var":
            return env[e[1]]
        if k == "const":
            return np.int64(e[1])  # type: ignore[return-value]
        if k == "const_b":
            return np.bool_(e[1])  # type: ignore[return-value]
        if k == "not":
            return np.logical_not(self.ev(e[1], env))
        if k == "mulc":
            return self.ev(e[1], env) * e[2]
        if k == "minc":
            return np.minimum(self.ev(e[1], env), e[2])
        f = {"and": np.logical_and, "or": np.logical_or, "eqb": np.equal, "lt": np.less, "le": np.less_equal,
             "eq": np.equal, "ne": np.not_equal, "add": np.add, "sub": np.subtract}[k]
        return f(self.ev(e[1], env), self.ev(e[2], env))  # type: ignore[no-any-return]

    def truth(self, flag: bool) -> float:
        """Pr(True) by enumerating every draw on its own grid axis."""
        ndraw = sum(1 for s in self.stmts if s[0] in ("bern", "pois"))
        env: dict = {"flag": np.bool_(flag)}  # type: ignore[type-arg]
        w: np.ndarray = np.ones([1] * ndraw)
        axis = 0
        for s in self.stmts:
            if s[0] == "set":
                env[s[1]] = self.ev(s[2], env)
                continue
            shape = [1] * ndraw
            if s[0] == "bern":
                shape[axis] = 2
                c = np.array([False, True]).reshape(shape)
                p = 0.1 + 0.2 * np.minimum(env[s[2][1]], 3) if s[2][0] == "pvar" else s[2][1]
                w = w * np.where(c, p, 1.0 - p)
                env[s[1]] = c
            else:
                shape[axis] = POIS_MAX
                x = np.arange(POIS_MAX).reshape(shape)
                w = w * stats.poisson.pmf(x, s[2])
                env[s[1]] = x
            axis += 1
        out = np.broadcast_to(self.ev(self.out, env), w.shape)
        return float(np.sum(w * out))


@pytest.mark.parametrize("seed", range(60))
def test_generated_programs_match_brute_force(seed: int) -> None:
    g = Gen(seed)
    src = g.program()
    prog = api.load(src)
    for flag in (True, False):
        r = prog.query({"flag": flag})
        truth = g.truth(flag)
        assert r.lower_bound <= truth + 1e-13 and truth - 1e-13 <= r.upper_bound, (src, r.lower_bound, truth,
                                                                                    r.upper_bound, r.method)
        assert r.upper_bound - r.lower_bound < 1e-12, (src, r.lower_bound, r.upper_bound, r.method, r.notes)


def test_generated_programs_use_the_method() -> None:
    used = 0
    for seed in range(30):
        g = Gen(seed)
        used += "discrete" in api.load(g.program()).query({"flag": True}).method
    assert used >= 10


# --- closed forms ----------------------------------------------------------------------------------

@pytest.mark.parametrize("l1,l2,cap", [(2.5, 1.5, 7), (0.0, 3.0, 2), (30.0, 45.0, 80), (1e-9, 1e-12, 0),
                                       (400.0, 900.0, 1290)])
def test_sum_of_poissons_is_poisson(l1: float, l2: float, cap: int) -> None:
    r = run("poisson_sum", {"rate1": l1, "rate2": l2, "cap": cap})
    assert "discrete" in r.method
    assert_tight(r, float(stats.poisson(l1 + l2).cdf(cap)), 1e-9)


def test_tiny_probabilities_keep_their_digits() -> None:
    r = api.load("bool F(double p) { a ~ Bernoulli(p); b ~ Bernoulli(p); c ~ Bernoulli(p);"
                 " return (a && b) && (c == a); }").query({"p": 1e-70})
    assert "discrete" in r.method
    assert 0.999e-210 < r.lower_bound <= 1e-210  # (the upper bound is the built-in engine's, on b)


KOFN = """bool K(double[] p, int k) {
  bool[40] atleast;
  atleast[0] = True;
  for (int i = 0; i < len(p); i++) {
    bool hit ~ Bernoulli(p[i]);
    for (int j = k; j >= 1; j--) atleast[j] = atleast[j] || (atleast[j - 1] && hit);
  }
  return atleast[k];
}"""


@pytest.mark.parametrize("n,k,p", [(10, 3, 0.2), (32, 16, 0.55), (32, 30, 0.97), (24, 1, 0.01)])
def test_k_of_n_is_a_binomial_tail(n: int, k: int, p: float) -> None:
    r = api.load(KOFN).query({"p": [p] * n, "k": k})
    assert ("discrete" in r.method) == (k > 1)  # 1 of n is a read-once or: the built-in engine's
    assert_tight(r, float(stats.binom(n, p).sf(k - 1)))


def _poisson_binomial_tail(ps: np.ndarray, k: int) -> float:
    dist = np.zeros(len(ps) + 1)
    dist[0] = 1.0
    for p in ps:
        dist[1:] = dist[1:] * (1 - p) + dist[:-1] * p
        dist[0] *= 1 - p
    return float(dist[k:].sum())


@pytest.mark.parametrize("n", [16, 32])
def test_pseudo_bernoulli_k_of_n_is_a_poisson_binomial(n: int) -> None:
    p = json.loads((DATA / f"k_of_n{n}.json").read_text())
    r = run("k_of_n", p)
    assert "discrete" in r.method
    mu, var, pd = (np.array(p[x]) for x in ("mu", "var", "pdrop"))
    ps = (1 - pd) * PHI((p["thr"] - mu) / np.sqrt(var))
    assert_tight(r, _poisson_binomial_tail(ps, p["k"]), 1e-10)


def test_absorbing_chain_is_a_matrix_power() -> None:
    p = json.loads((DATA / "absorbing_chain.json").read_text())
    dist = np.zeros(4)
    dist[2 * p["b1_0"] + p["b0_0"]] = 1.0
    for u in p["up"]:
        P = np.array([[1, 0, 0, 0], [1 - u, 0, u, 0], [0, 1 - u, 0, u], [0, 0, 0, 1]])
        dist = dist @ P
    assert_tight(run("absorbing_chain", p), 1 - dist[0])


@pytest.mark.parametrize("T", [12, 20, 50])
def test_markov_state_read_twice(T: int) -> None:
    p = json.loads((DATA / f"markov_twice_T{T}.json").read_text())
    v = np.array([0.0, 1.0]) if p["s0"] else np.array([1.0, 0.0])
    for a, b in zip(p["stay"], p["rise"]):
        v = v @ np.array([[1 - b, b], [1 - a, a]])
    assert_tight(run("markov_twice", p), float(v[1]))


def _token_ring_truth(x0: list[bool], p: float, steps: int) -> float:
    n = len(x0)
    states = np.array([[(s >> i) & 1 for i in range(n)] for s in range(2 ** n)], dtype=bool)
    left = np.roll(states, 1, axis=1)
    tok = states != left
    tok[:, 0] = ~tok[:, 0]
    dist = np.zeros(2 ** n)
    dist[sum(int(b) << i for i, b in enumerate(x0))] = 1.0
    for _ in range(steps):
        new = np.zeros_like(dist)
        for c in range(2 ** n):
            pas = np.array([(c >> i) & 1 for i in range(n)], dtype=bool)
            pc = p ** pas.sum() * (1 - p) ** (n - pas.sum())
            mv = pas & tok
            nxt = np.where(mv, left, states)
            nxt[:, 0] = np.where(mv[:, 0], ~left[:, 0], states[:, 0])
            code = (nxt * (1 << np.arange(n))).sum(axis=1)
            np.add.at(new, code, dist * pc)
        dist = new
    return float(dist[tok.sum(axis=1) == 1].sum())


@pytest.mark.parametrize("params", ["token_ring3.json", "token_ring6.json"])
def test_token_ring_against_its_markov_chain(params: str) -> None:
    p = json.loads((DATA / params).read_text())
    assert_tight(run("token_ring", p), _token_ring_truth(p["x0"], p["p"], p["steps"]))


# --- speed, limits, the rest of the engine -----------------------------------------------------------

def test_read_twice_per_step_is_fast() -> None:
    p = json.loads((DATA / "markov_twice_T30.json").read_text())
    t0 = time.perf_counter()
    r = run("markov_twice", p)
    assert time.perf_counter() - t0 < 0.5 and r.upper_bound - r.lower_bound < 1e-12
    prog = api.load(DATA / "markov_twice.psp")
    prog.query(p)
    t0 = time.perf_counter()
    for _ in range(10):
        prog.query(p)
    assert (time.perf_counter() - t0) / 10 < 0.05


def test_batch_rows_get_their_own_answers() -> None:
    prog = api.load(DATA / "poisson_sum.psp")
    cands = [{"rate1": a, "rate2": b, "cap": 7} for a, b in [(2.5, 1.5), (0.1, 0.2), (6.0, 3.0), (0.0, 0.0)]]
    b = prog.query_batch(cands)
    for c, lo, hi in zip(cands, b.lower_bound, b.upper_bound):
        truth = stats.poisson(c["rate1"] + c["rate2"]).cdf(7)
        assert lo <= truth <= hi and hi - lo < 1e-12


def test_invalid_random_parameter_counts_as_neither() -> None:
    """p = 0.6 * n exceeds 1 for n >= 2: the program has no result on those runs (the sampler calls them
    invalid); the interval covers every way of assigning them a result."""
    r = api.load("bool F() { n ~ Poisson(1.0); c ~ Bernoulli(0.6 * n); d ~ Bernoulli(0.5);"
                 " return c != d && n < 5; }").query({})
    pmf = stats.poisson(1.0).pmf
    true = 0.5 * (pmf(0) + pmf(1))  # n = 0: c False, d True; n = 1: c xor d, 0.5
    bad = 1 - pmf(0) - pmf(1)
    assert r.lower_bound <= true and r.upper_bound >= true + bad - 1e-12
    assert r.upper_bound - r.lower_bound < bad + 1e-12 and any("invalid parameter" in n for n in r.notes)


LIMIT = """bool F(double lam) {
  int s = 0;
  for (int i = 0; i < 3; i++) { int x ~ Poisson(lam); s = s * 100000 + x; }
  return s % 7 != 3;
}"""


def test_table_limit_gives_a_note_not_an_oom() -> None:
    code = ("import resource, json, psp_lang\n"
            "resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))\n"
            f"prog = psp_lang.load({LIMIT!r})\n"
            "r = prog.query({'lam': 5000.0})\n"
            "b = prog.query_batch([{'lam': 5000.0}, {'lam': 0.5}, {'lam': 5000.0}])\n"
            "print(json.dumps([r.lower_bound, r.upper_bound, r.notes, b.lower_bound.tolist(), b.upper_bound.tolist()]))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                         cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    lo, hi, notes, blo, bhi = json.loads(out.stdout)
    assert 0 <= lo <= hi <= 1 and any("states (limit" in n for n in notes), notes
    # in a batch, the rows that fit stay exact: the pass halves the rows until only single rows are cut
    x = np.arange(16)
    pmf = stats.poisson(0.5).pmf(x)
    s = (x[:, None, None] * 10**10 + x[None, :, None] * 10**5 + x[None, None, :])
    truth = float(np.sum(pmf[:, None, None] * pmf[None, :, None] * pmf[None, None, :] * (s % 7 != 3)))
    assert blo[1] <= truth <= bhi[1] and bhi[1] - blo[1] < 1e-12
    assert blo[0] == lo and bhi[0] == hi and blo[2] == lo


def test_huge_rate_is_left_to_the_cdfs_or_noted() -> None:
    r = api.load("bool F(double l) { n ~ Poisson(l); return n <= l; }").query({"l": 1e15})
    assert r.lower_bound <= 0.5 + 1e-6 and r.upper_bound >= 0.5  # read once: the built-in cdfs take it
    r = api.load("bool F(double l) { n ~ Poisson(l); m ~ Poisson(l); return n + m <= 2.0 * l; }").query({"l": 1e12})
    assert r.lower_bound <= 0.5 <= r.upper_bound


def test_examples_do_not_change_method() -> None:
    """The shipped examples are Gaussian or read-once over their Bernoulli draws: the built-in engine keeps them."""
    for psp in sorted(EXAMPLES.glob("*.psp")):
        p = json.loads((EXAMPLES / f"{psp.stem}.params.json").read_text())
        assert "discrete" not in api.load(psp).query(p).method, psp.name


def test_cli_end_to_end() -> None:
    out = subprocess.run([sys.executable, "-m", "psp_lang", "query", str(DATA / "absorbing_chain.psp"),
                          str(DATA / "absorbing_chain.json"), "--no-sampling", "--format", "json"],
                         capture_output=True, text=True, timeout=120, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["method"] == "discrete" and d["upper_bound"] - d["lower_bound"] < 1e-12
    assert math.isclose(d["lower_bound"], 0.269781774978, rel_tol=1e-9)


def test_batch_of_generated_programs() -> None:
    for seed in range(5):
        g = Gen(100 + seed)
        b = api.load(g.program()).query_batch([{"flag": True}, {"flag": False}, {"flag": True}])
        for k, flag in enumerate((True, False, True)):
            t = g.truth(flag)
            assert b.lower_bound[k] <= t + 1e-13 and t - 1e-13 <= b.upper_bound[k]
            assert b.upper_bound[k] - b.lower_bound[k] < 1e-12


@pytest.mark.parametrize("expr,truth", [
    # -0.0 and 0.0 compare equal but are different values: 1 / x tells them apart (n = 0 gives -0.0)
    ("double x = (n - 1) * 0.0; return 1.0 / x > 0;", lambda k: k >= 1),
    # NaN (sqrt of a negative count difference) fails every comparison
    ("double x = sqrt(n - 2.0); return !(x < 1.0);", lambda k: (k < 2) | (k >= 3)),
    # int division by a count that may be 0 (inf or NaN in the program's arithmetic)
    ("double x = 3.0 / n; return x >= 1.0 || x != x;", lambda k: (k <= 3)),
    ("int y = n * n - 3 * n; return y / 10.0 <= 0.4 && y % 3 != 1;",
     lambda k: ((k * k - 3 * k) / 10.0 <= 0.4) & (np.fmod(k * k - 3 * k, 3) != 1)),
])
def test_point_masses_are_decided_as_the_program_decides(expr: str, truth) -> None:  # type: ignore[no-untyped-def]
    src = f"bool F(double lam) {{ int n ~ Poisson(lam); int m ~ Poisson(0.5); bool c = m < 2; {expr[:-1]} && c; }}"
    r = api.load(src.replace("return ", "bool out = ").replace(" && c; }", "; return out && c && (m != n || m == n); }")) \
        .query({"lam": 1.7})
    k = np.arange(60)
    with np.errstate(all="ignore"):
        t = float(np.sum(stats.poisson(1.7).pmf(k)[truth(k.astype(float))])) * stats.poisson(0.5).cdf(1)
    assert "discrete" in r.method
    assert r.lower_bound <= t + 1e-13 and t - 1e-13 <= r.upper_bound and r.upper_bound - r.lower_bound < 1e-12


def test_a_long_sum_of_counts_is_exact_and_keeps_a_small_table() -> None:
    """1000 Poisson draws summed: the states lighter than the weight floor are dropped after each split, so
    the table holds the sum's plausible values (~sqrt(T)), not every value it ever reached (~T); T = 3000
    took minutes before (the fuzzer's case)."""
    src = ("bool F(double[] lam, int cap) {\n  int total = 0;\n  for (int i = 0; i < len(lam); i++) {\n"
           "    int k ~ Poisson(lam[i]);\n    total = total + k;\n  }\n  return total <= cap;\n}\n")
    r = api.load(source=src).query({"lam": [0.5] * 1000, "cap": 531})
    truth = stats.poisson.cdf(531, 500.0)
    assert r.method == "discrete" and r.lower_bound <= truth <= r.upper_bound
    assert r.upper_bound - r.lower_bound < 1e-10
