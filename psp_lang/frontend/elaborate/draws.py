"""Draws: a distribution call on the right of an assignment in, one random IR node (or a vector's elements) out.

The families, their arity, result type and argument rules come from ``distributions.FAMILIES``, so a
family registered there is callable from a program with no change here. Constant arguments are checked
against the rules at compile time; the vector form ``Gaussian(Mu, Sigma)`` checks its covariance too.
"""

from __future__ import annotations

import math

import numpy as np

from ... import diagnostics as D
from ...distributions import FAMILIES, Family, covariance_problem
from ...ir.program import RANDOM, Node
from .. import ast as A
from .calls import Calls
from .values import Arr, Scalar, Value, type_text


class Draws(Calls):
    """Distribution calls: one random node per draw, arguments checked against the family's rules."""
    def draw(self, e: A.Call, target: str) -> Value:
        """The value of a draw from a family, labelled with the target variable's name."""
        name = e.func
        fam = FAMILIES[name]
        if len(e.args) != fam.arity:
            raise self.fail(D.wrong_arg_count(e.span, name, f"{fam.arity} argument"
                                              f"{'s' if fam.arity > 1 else ''} ({fam.signature})",
                                              len(e.args)))
        vals = [self.expr(a) for a in e.args]
        if name == "Gaussian" and isinstance(vals[0], Arr):
            return self.mvn(e, vals, target)
        args: list[Scalar] = []
        for v, a in zip(vals, e.args):
            s = self.scalar(v, a.span, f"an argument of {name}")
            if s.ty == "bool":
                raise self.fail(D.type_mismatch(a.span, f"argument of {name}", "a number", "bool"))
            args.append(s)
        self.check_dist_args(e, fam, args)
        ref = self.node(fam.op, fam.result, tuple(a.ref for a in args), e.span)
        self.nodes[ref].label = target
        return Scalar(fam.result, ref)

    def check_dist_args(self, e: A.Call, fam: Family, args: list[Scalar]) -> None:
        """The family's rules, on the arguments that are constants (the others are checked when sampling)."""
        for r in fam.rules:
            n = self.nodes[args[r.index].ref]
            if n.op != "const":
                continue
            x = float(n.value)
            if math.isfinite(x) and bool(r.ok(np.asarray(x))):
                continue
            span = e.args[r.index].span
            if r.limit is not None and math.isfinite(x):
                raise self.fail(D.dist_arg_too_large(span, fam.name, f"the {fam.params[r.index]}", n.attr,
                                                     f"{r.limit:g}", r.why))
            raise self.fail(D.dist_arg(span, fam.name, f"{r.message}, found {n.attr}"))

    def mvn(self, e: A.Call, vals: list[Value], target: str) -> Value:
        """The elements of a vector draw ``Gaussian(Mu, Sigma)``, its shapes and covariance checked."""
        mu, sigma = vals
        assert isinstance(mu, Arr)
        if len(mu.shape) != 1 or mu.base == "bool":
            raise self.fail(D.dist_signature(e.args[0].span, "Gaussian", D.elab_mvn_mean_shape(type_text(mu))))
        k = mu.shape[0]
        if not isinstance(sigma, Arr) or sigma.shape != (k, k) or sigma.base == "bool":
            raise self.fail(D.dist_signature(e.args[1].span, "Gaussian",
                                             D.elab_mvn_covariance_shape(k, type_text(sigma))))
        self.tick(e.span, k * k + k)
        self.materialize(mu)
        self.materialize(sigma)
        cells = [self.nodes[r] for r in sigma.elems]
        if all(c.op == "const" for c in cells):
            m = np.array([float(c.value) for c in cells]).reshape(k, k)
            problem = covariance_problem(m)
            if problem:
                raise self.fail(D.dist_arg(e.args[1].span, "Gaussian", problem))
        ref = self.node("mvn", f"double[{k}]", tuple(mu.elems) + tuple(sigma.elems), e.span, k)
        self.nodes[ref].label = target
        elems = []
        for j in range(k):
            self.tick(e.span)
            r = len(self.nodes)
            self.nodes.append(Node(r, "elem", "double", (ref,), RANDOM, j, e.span, self.ctx, ref, f"{target}[{j}]"))
            elems.append(r)
        return Arr("double", (k,), elems)

