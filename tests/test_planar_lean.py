"""The planar cone's lean path (inference/lean_cone.py): the same bounds as the full planar path (or tighter)
on Figure 1's random parameter sets, containing a high-precision truth; one row equal to the batch bit for
bit; other literal directions and signs; and every case it must not certify (ill-conditioned covariance,
near-parallel normals, NaN, extreme magnitudes, a cone of pi or more) left to the full path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import mpmath as mp
import numpy as np
import pytest

import psp_lang
from psp_lang.inference.lean_cone import _lean_one, lean_cone
from psp_lang.inference.planar import PlanarInfo, planar_bounds, planar_full

EX = Path(__file__).resolve().parent.parent / "examples"
FIG1 = psp_lang.load(EX / "avoid_obstacle_any.psp")

MIXED = """bool F(double[,] x, double[,] y, double[2] Mu, double[2,2] Sigma)
{
  w = Gaussian(Mu, Sigma);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    ok = ok && ((w[0]*x[i,0] + w[1]*x[i,1]) > 0) && ((w[0]*y[i,0] + w[1]*y[i,1]) < 0);
  }
  return ok;
}
"""
PAIRS = """bool F(double[,] x, double[,] y, double[2] Mu, double[2,2] Sigma)
{
  w = Gaussian(Mu, Sigma);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    ok = ok && !(((w[0]*x[i,0] + w[1]*x[i,1]) <= 0) || ((w[0]*y[i,0] + w[1]*y[i,1]) <= 0));
  }
  return ok;
}
"""


def fig1_params(T: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """benchmarks/accuracy.py's generator for Figure 1."""
    s = np.arange(T) / max(T - 1, 1)
    x = np.stack([1.0 + 2.0 * s, rng.uniform(-1, 1) * np.sin(s * rng.uniform(1, 6)) + rng.uniform(-0.5, 0.5)], 1)
    x += rng.normal(0, 0.05, size=x.shape)
    A = rng.normal(size=(2, 2))
    return {"x": x, "Mu": np.array([rng.uniform(0.2, 2.0), rng.uniform(-0.5, 0.5)]),
            "Sigma": A @ A.T * rng.uniform(0.02, 0.3) + np.eye(2) * 0.01}


def _setup(prog: Any, p: dict[str, Any]) -> tuple[PlanarInfo, np.ndarray]:
    qp = prog.compiled(p)
    (info,) = qp.bounds.planar.values()
    return info, qp.evaluate(p, None, None)[None]


def _vals(prog: Any, ps: list[dict[str, Any]]) -> tuple[PlanarInfo, np.ndarray]:
    info, _ = _setup(prog, ps[0])
    qp = prog.compiled(ps[0])
    return info, np.concatenate([qp.evaluate(p, None, None)[None] for p in ps])


def wedge_truth(normals: np.ndarray, mu: np.ndarray, S: np.ndarray, dps: int = 30) -> float:
    """Pr(n_i . w < 0 for all i), w ~ N(mu, S), in mpmath: the whitened wedge's mass as an integral over its
    directions of the mass per radian from the apex (the normals lie in an arc below pi)."""
    with mp.workdps(dps):
        S00, S01, S11 = (mp.mpf(float(v)) for v in (S[0, 0], S[0, 1], S[1, 1]))
        l00 = mp.sqrt(S00)
        l10 = S01 / l00
        l11 = mp.sqrt(S11 - l10 * l10)
        m0, m1 = mp.mpf(float(mu[0])), mp.mpf(float(mu[1]))
        ap0 = -m0 / l00
        ap1 = -(m1 + l10 * ap0) / l11  # apex -L^-1 mu
        ref = None
        lo, hi = -mp.inf, mp.inf
        for n in normals:
            a, b = mp.mpf(float(n[0])), mp.mpf(float(n[1]))
            v0, v1 = a * l00 + b * l10, b * l11  # L^T n: constraint v . (xi - apex) < 0
            ang = mp.atan2(v1, v0)
            ref = ang if ref is None else ref
            d = ang - ref
            d = d - 2 * mp.pi * mp.floor((d + mp.pi) / (2 * mp.pi))
            lo, hi = max(lo, d + mp.pi / 2), min(hi, d + 3 * mp.pi / 2)
        if hi <= lo:
            return 0.0

        def ray(th: Any) -> Any:
            u0, u1 = mp.cos(th + ref), mp.sin(th + ref)
            a = ap0 * u0 + ap1 * u1
            c = ap0 * ap0 + ap1 * ap1 - a * a
            return mp.exp(-c / 2) / (2 * mp.pi) * (mp.exp(-a * a / 2) - a * mp.sqrt(2 * mp.pi) * mp.ncdf(-a))

        return float(mp.quad(ray, [lo, hi]))


def test_fig1_random_sets_equal_the_full_path_or_tighter() -> None:
    rng = np.random.default_rng(7)
    ps = [fig1_params(int(rng.choice([10, 50, 300])), rng) for _ in range(150)]
    by_len: dict[int, list[dict[str, Any]]] = {}
    for p in ps:
        by_len.setdefault(len(p["x"]), []).append(p)
    certified = 0
    for group in by_len.values():
        info, vals = _vals(FIG1, group)
        full = planar_full(info, vals)
        got = planar_bounds(info, vals)
        lean = lean_cone(info.lean, vals) if info.lean is not None else None
        assert lean is not None
        certified += int(lean[3].sum())
        both = full.exact & got.exact
        assert np.all(got.p_lo[both] >= full.p_lo[both] - 1e-12) and np.all(got.q_lo[both] >= full.q_lo[both] - 1e-12)
        # the explain list: upper bounds at least the full path's, and as tight to 1e-13
        assert np.all(got.conj_fail >= full.conj_fail - 1e-16) and np.all(got.conj_fail <= full.conj_fail + 1e-13)
    assert certified >= 140


@pytest.mark.parametrize("seed", range(6))
def test_fig1_contains_a_high_precision_truth(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    p = fig1_params(300 if seed % 2 else 50, rng)
    info, vals = _setup(FIG1, p)
    pb = planar_bounds(info, vals)
    assert pb.exact[0]
    truth = wedge_truth(-p["x"], p["Mu"], p["Sigma"])
    assert pb.p_lo[0] <= truth <= 1.0 - pb.q_lo[0], (pb.p_lo[0], truth, 1.0 - pb.q_lo[0])
    assert 1.0 - pb.q_lo[0] - pb.p_lo[0] < 2e-12


def test_one_row_equals_the_batch_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    ps = [fig1_params(40, rng) for _ in range(30)]
    info, vals = _vals(FIG1, ps)
    assert info.lean is not None
    batch = lean_cone(info.lean, vals)
    assert batch is not None and batch[3].all()
    for k in range(len(ps)):
        lc = info.lean
        v = vals[k:k + 1]
        one = _lean_one(lc, v[0, lc.c0], v[0, lc.c1], v[0, lc.small], np.abs(v[0, lc.mag]))
        assert one is not None
        for a, b in zip(one, batch):
            assert np.array_equal(a[0], b[k])


def _two_sets(rng: np.random.Generator, T: int, turn: float) -> dict[str, np.ndarray]:
    """x normals in one arc, y normals in the opposite arc (the literal y . w < 0 is the same cone side),
    all turned by `turn` (so that neither coordinate, or only the second, has a common sign)."""
    th = rng.uniform(-0.6, 0.6, size=T) + turn
    th2 = rng.uniform(-0.6, 0.6, size=T) + turn + np.pi
    r = rng.uniform(0.5, 2.0, size=(2, T))
    A = rng.normal(size=(2, 2))
    return {"x": np.stack([np.cos(th), np.sin(th)], 1) * r[0, :, None],
            "y": np.stack([np.cos(th2), np.sin(th2)], 1) * r[1, :, None],
            "Mu": np.array([rng.uniform(0.2, 2.0), rng.uniform(-0.5, 0.5)]) @ np.array(
                [[np.cos(turn), np.sin(turn)], [-np.sin(turn), np.cos(turn)]]),
            "Sigma": A @ A.T * 0.1 + np.eye(2) * 0.02}


@pytest.mark.parametrize("turn", [0.0, 1.4, np.pi / 2, 2.5, -1.2])
def test_mixed_signs_and_either_axis_match_the_full_path_and_truth(turn: float) -> None:
    prog = psp_lang.load(source=MIXED)
    rng = np.random.default_rng(int(10 * turn) + 50)
    ps = [_two_sets(rng, 20, turn) for _ in range(8)]
    info, vals = _vals(prog, ps)
    assert info.lean is not None and info.lean.sign == 0.0
    lean = lean_cone(info.lean, vals)
    assert lean is not None and lean[3].all()
    full = planar_full(info, vals)
    assert full.exact.all()
    assert np.all(np.abs(lean[0] - full.p_lo) < 1e-12) and np.all(np.abs(lean[1] - full.q_lo) < 1e-12)
    for k, p in enumerate(ps[:3]):
        truth = wedge_truth(np.concatenate([-p["x"], p["y"]]), p["Mu"], p["Sigma"])
        assert lean[0][k] <= truth <= 1.0 - lean[1][k]
        one = lean_cone(info.lean, vals[k:k + 1])
        assert one is not None
        assert all(np.array_equal(a[0], b[k]) for a, b in zip(one, lean))


def test_two_literals_per_conjunct_sum_their_failures() -> None:
    prog = psp_lang.load(source=PAIRS)
    rng = np.random.default_rng(5)
    p = _two_sets(rng, 12, 0.3)
    p["y"] = -p["y"]  # both literals '> 0' with normals on the same side
    info, vals = _setup(prog, p)
    assert info.lean is not None and info.lean.starts is not None
    pb, full = planar_bounds(info, vals), planar_full(info, vals)
    assert pb.exact[0] and pb.conj_fail.shape == full.conj_fail.shape == (1, 12)
    assert np.all(pb.conj_fail >= full.conj_fail - 1e-16) and np.all(pb.conj_fail <= full.conj_fail + 1e-13)
    assert abs(pb.p_lo[0] - full.p_lo[0]) < 1e-12


def _fig1(x: np.ndarray, mu: Any = (1.0, 0.6), S: Any = ((0.04, 0.01), (0.01, 0.09))) -> dict[str, np.ndarray]:
    return {"x": np.asarray(x, float), "Mu": np.asarray(mu, float), "Sigma": np.asarray(S, float)}


def _base_x(T: int = 30) -> np.ndarray:
    return np.stack([1.0 + 0.05 * np.arange(T), 0.8 * np.sin(np.arange(T) / T * 3) - 0.2], axis=1)


@pytest.mark.parametrize("case", ["ill_conditioned", "near_parallel", "nan", "tiny", "huge", "half_turn", "zero_row"])
def test_cases_it_must_not_certify_go_to_the_full_path(case: str) -> None:
    x = _base_x()
    p = _fig1(x)
    if case == "ill_conditioned":  # kappa ~ 1e4
        p["Sigma"] = np.array([[1.0, 0.0], [0.0, 1e-8]])
    elif case == "near_parallel":  # every normal within 1e-9 of the first
        p["x"] = np.stack([np.ones(30), 1e-9 * np.arange(30)], 1)
    elif case == "nan":
        p["x"][3, 1] = np.nan
    elif case == "tiny":
        p["x"] = x * 1e-150
    elif case == "huge":
        p["x"] = x * 1e150
    elif case == "half_turn":  # normals spanning more than pi: an empty cone
        p["x"] = np.concatenate([x, [[-1.0, 0.5], [-1.0, -0.5]]])
    else:
        p["x"] = np.concatenate([x, [[0.0, 0.0]]])
    try:
        info, vals = _setup(FIG1, p)
    except Exception:  # noqa: BLE001  (NaN may be refused by the parameter checks: nothing to bound)
        assert case == "nan"
        return
    lean = lean_cone(info.lean, vals) if info.lean is not None else None
    assert lean is None or not lean[3][0]
    pb, full = planar_bounds(info, vals), planar_full(info, vals)
    for a, b in zip(pb, full):
        assert np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("scale", [1e-90, 1e-40, 1.0, 1e40, 1e90])
def test_scaled_inputs_keep_the_truth(scale: float) -> None:
    """Pr(w . (a x_i) > 0) does not depend on a > 0, nor on scaling Sigma by b and Mu by sqrt(b)."""
    rng = np.random.default_rng(11)
    p = fig1_params(50, rng)
    truth = wedge_truth(-p["x"], p["Mu"], p["Sigma"])
    for q in (dict(p, x=p["x"] * scale), dict(p, Mu=p["Mu"] * scale, Sigma=p["Sigma"] * scale * scale)):
        r = FIG1.query(q)
        assert r.lower_bound <= truth <= r.upper_bound
        assert r.upper_bound - r.lower_bound < 1e-11


def test_mean_at_the_apex_is_the_angle_over_two_pi() -> None:
    """Mu = 0: both offsets 0 (the one-row path leaves that to the batch path's Owen formula)."""
    th = np.linspace(0.2, 1.1, 25)
    p = _fig1(np.stack([np.cos(th), np.sin(th)], 1), mu=(0.0, 0.0), S=((1.0, 0.0), (0.0, 1.0)))
    info, vals = _setup(FIG1, p)
    lean = lean_cone(info.lean, vals) if info.lean is not None else None
    assert lean is not None and lean[3][0]
    truth = (np.pi - 0.9) / (2 * np.pi)
    assert lean[0][0] <= truth <= 1.0 - lean[1][0] and 1.0 - lean[1][0] - lean[0][0] < 1e-12


def test_figure1_at_length_takes_the_lean_path() -> None:
    p = {k: np.asarray(v, float) for k, v in __import__("json").loads((EX / "avoid_obstacle_any.T300.json")
                                                                       .read_text()).items()}
    info, vals = _setup(FIG1, p)
    lean = lean_cone(info.lean, vals) if info.lean is not None else None
    assert lean is not None and lean[3][0]
    r = FIG1.query(p)
    assert r.upper_bound - r.lower_bound < 1e-12 and r.method == "exact-polygon"


def test_chunked_batch_equals_one_chunk(monkeypatch: pytest.MonkeyPatch) -> None:
    import psp_lang.inference.lean_cone as lean_mod

    rng = np.random.default_rng(9)
    ps = [fig1_params(40, rng) for _ in range(7)]
    ps[3]["Sigma"] = np.array([[1.0, 0.0], [0.0, 1e-8]])  # a row left to the full path
    info, vals = _vals(FIG1, ps)
    assert info.lean is not None
    whole = lean_cone(info.lean, vals)
    monkeypatch.setattr(lean_mod, "CHUNK", 100)  # chunks of 2 rows, the last one of 1
    parts = lean_cone(info.lean, vals)
    assert whole is not None and parts is not None and not whole[3][3] and whole[3].sum() == 6
    for a, b in zip(whole, parts):
        assert np.array_equal(a, b)
    assert all(np.array_equal(a, b) for a, b in zip(planar_bounds(info, vals), planar_bounds(info, vals)))


def _bvn_truth(h: float, k: float, r: float) -> float:
    with mp.workdps(30):
        hh, kk, rr = mp.mpf(h), mp.mpf(k), mp.mpf(r)
        s = mp.sqrt(1 - rr * rr)
        cuts = sorted({mp.mpf(-40), min(hh, mp.mpf(0)), kk / rr if rr != 0 else mp.mpf(0)})
        return float(mp.quad(lambda x: mp.npdf(x) * mp.ncdf((kk - rr * x) / s), [-mp.inf] + [c for c in cuts if c < hh]
                             + [hh]))


def test_owen_formula_within_term_err_and_the_one_row_twin_equal() -> None:
    """The lean path's BVN (Owen's formula) against 30-digit quadrature on its domain (|r| < 1 - 1e-6, offsets
    clipped to 40), including tiny, zero, opposite and far offsets; the one-row twin gives the same double."""
    from psp_lang.inference.bvn import owen_lower
    from psp_lang.inference.lean_cone import _owen_one
    from psp_lang.inference.polygon import TERM_ERR

    rng = np.random.default_rng(0)
    cases = [(0.0, 1.0, 0.5), (0.0, -1.0, -0.5), (1e-300, 1.0, 0.3), (-1e-300, 2.0, -0.7), (0.0, 0.0, 0.9),
             (5.0, -5.0, -0.999999), (39.9, 39.9, 0.99), (-39.9, -39.9, 0.5), (-8.0, -8.0, 0.999998),
             (3.0, -3.0000001, -0.9999989)]
    cases += [(float(rng.normal() * 3), float(rng.uniform(-39, 39)), float(r))
              for r in rng.uniform(-1, 1, size=6) * (1 - 1e-6)]
    for h, k, r in cases:
        got = float(owen_lower(np.array([h]), np.array([k]), np.array([r]))[0])
        assert abs(got - _bvn_truth(h, k, r)) < TERM_ERR / 10, (h, k, r)
        if h != 0 and k != 0:
            assert _owen_one(h, k, r) == got


def test_far_offsets_are_clipped_not_refused() -> None:
    p = _fig1(_base_x(), mu=(60.0, 0.0), S=((1.0, 0.0), (0.0, 1.0)))  # every literal 60 sd from failing
    info, vals = _setup(FIG1, p)
    lean = lean_cone(info.lean, vals) if info.lean is not None else None
    assert lean is not None and lean[3][0] and lean[0][0] > 1.0 - 1e-11 and lean[1][0] == 0.0
    two = lean_cone(info.lean, np.concatenate([vals, vals]))
    assert two is not None and all(np.array_equal(a[0], b[0]) for a, b in zip(lean, two))


THR = """bool F(double[,] x, double[] t, double[2] Mu, double[2,2] Sigma)
{
  w = Gaussian(Mu, Sigma);
  bool ok = True;
  for (int i = 0; i < x.GetLength(0); i++)
  {
    ok = ok && ((w[0]*x[i,0] + w[1]*x[i,1]) > t[i]);
  }
  return ok;
}
"""


def test_thresholds_are_checked_per_row() -> None:
    prog = psp_lang.load(source=THR)
    x = _base_x(20)
    zero = dict(_fig1(x), t=np.zeros(20))
    one = dict(_fig1(x), t=np.where(np.arange(20) == 7, 0.3, 0.0))
    info, vals = _vals(prog, [zero, one])
    lean = lean_cone(info.lean, vals) if info.lean is not None else None
    assert lean is not None and lean[3].tolist() == [True, False]
    pb, full = planar_bounds(info, vals), planar_full(info, vals)
    for a, b in zip(pb, full):
        assert np.array_equal(a[1], b[1])
    assert abs(pb.p_lo[0] - full.p_lo[0]) < 1e-12
    assert lean_cone(info.lean, vals[1:]) is None
