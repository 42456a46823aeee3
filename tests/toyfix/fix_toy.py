"""A toy sinter fix that lives in tests/ only (found through SINTER_FIX_PATH): everything the
coupler learns about it is declared here, no other file names it.

``fix ID group sinter/toy target C rate R contraction Q [spread yes|no] [nan_after T]``

Field ``d_toy``: in every stagger iteration of a window ending at time t it contracts towards the
moving fixed point c_i(t) = C tag_i + R t,

    u_i^K = c_i(t) + q_i (u_i^{K-1} - c_i(t)),      u_i^0 = the accepted value,

so over a window u^K - c = q^K (u^L - c) exactly and the stagger's measure of eq 47 is the closed
form w_K = q^{K-1} (1 - q) / (1 - q^K) for one q. With ``spread yes`` the factors differ per atom,
q_i = Q (+-1) (1 + tag_i mod 4) / 4 (eight values of both signs): a stiff fixed point for a single
relaxation factor. It declares feeds_mechanics so that the stagger iterates (its mechanics input
never changes, so LAMMPS runs once per window). ``nan_after T``: from time T on, the atom with
tag 1 gets a NaN in every iteration (a numerical failure on the one rank that owns it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coupler import api
from coupler.arrays import global_sum
from fixes.base import SinterFix


@dataclass
class ToyParams:
    target: float = 1.0
    rate: float = 0.0
    contraction: float = 0.1
    spread: bool = False
    nan_after: float = 1e300

    def validate(self, kw) -> None:
        if not -1.0 < self.contraction < 1.0:
            raise kw.error("contraction must lie in (-1, 1)")


class ToyFix(SinterFix):
    style = "toy"
    Params = ToyParams
    provides = ("toy",)
    fields = ("toy",)
    feeds_mechanics = True
    mask = api.SETUP | api.AFTER_MECHANICS
    columns = (api.Column("toy_mean", "{:>10.5g}", unit="toy"),)
    converge = (api.Converged("toy", "toy"),)
    post_fields = (api.PostField("toy", "toy", "toy field u"),)
    outputs = (api.Output("toy_updates"),)
    global_vector = (api.Global("toy_mean", "toy", "mean of the toy field"),)
    keyword_units = (("target", "U", "1"), ("rate", "R", "1"), ("contraction", "C", "1"), ("nan_after", "T", "time"))

    def parse(self, kw) -> None:
        p = self.params
        while kw.more():
            word = kw.keyword()
            if word in ("target", "rate", "contraction", "nan_after"):
                setattr(p, word, kw.float(word))
            elif word == "spread":
                p.spread = kw.choice("spread", ("yes", "no")) == "yes"
            else:
                raise kw.unknown(word)

    def init(self) -> None:
        self.updates = 0

    def fixed_point(self, tags, time):
        return self.params.target * tags + self.params.rate * time

    def factors(self, tags):
        p = self.params
        if not p.spread:
            return np.full(len(tags), p.contraction)
        return p.contraction * np.where(tags % 2, 1.0, -1.0) * (1 + tags % 4) / 4.0

    def setup(self, ctx) -> None:
        eng = ctx.engine
        eng.field("toy")[...] = self.fixed_point(eng.tags(), eng.time)

    def after_mechanics(self, ctx) -> None:
        eng = ctx.engine
        tags = eng.tags().astype(float)
        c = self.fixed_point(tags, eng.time)
        u = eng.field("toy")
        u[...] = c + self.factors(eng.tags()) * (u - c)
        if eng.time > self.params.nan_after:
            u[eng.tags() == 1] = np.nan
        self.updates += 1

    def mechanics_inputs(self):
        return None   # nothing the mechanics reads changes: LAMMPS runs once per window

    def values(self, ctx) -> dict:
        eng = ctx.engine
        return {"toy_mean": global_sum(eng.comm, eng.field("toy").sum()) / max(eng.natoms, 1)}

    def global_values(self, ctx) -> dict:
        return self.values(ctx)

    def summary(self) -> dict:
        return {"toy_updates": self.updates}
