"""``fix ID group sinter/soften``: temperature-softened contact stiffness (docs/model.md sec. 2).

Syntax (one default law, then per-type overrides; LAMMPS type ranges ``N``, ``I*J``, ``*J``, ``I*``)::

    fix ID group sinter/soften law zohdi theta_star T [kmin_ratio R] [type N law ...] ...
    fix ID group sinter/soften law table T1 F1 T2 F2 ... [type N law ...] ...
    fix ID group sinter/soften law arrhenius theta_ref T activation TA [kmin_ratio R] [type N law ...]

Each particle of the fix group gets a stiffness factor s_i = K(theta_i)/K_0 in (0, 1], written to
the per-atom field ``d_stiffness`` that ``pair_style granular/soften`` and ``fix wall/gran/soften``
read every step (the pair style scales a contact by the harmonic mean 2 s_i s_j/(s_i + s_j), a
wall contact by s_i; the bonds of ``sinter/bond ... soften ID`` use the same pair rule). Particles
outside the group keep s = 1. Laws (temperatures in K):

- ``zohdi`` (the paper, the likely reading of its OCR): K(theta) = max(K_0 (1 - theta/theta*), K_min),
  i.e. s = max(1 - theta/theta*, kmin_ratio), kmin_ratio = K_min/K_0 (default 0.01: the paper's
  K_min = 1e5 N/m^2 over K_0 = 1e7 N/m^2). Continuous, with a kink where the floor takes over.
- ``table T1 F1 T2 F2 ...``: s linear in theta between the points (increasing T), held constant
  beyond the ends (numpy.interp); factors in (0, 1].
- ``arrhenius``: s = clip(exp(TA (1/theta - 1/theta_ref)), kmin_ratio, 1): 1 up to theta_ref,
  thermally activated decay above it; TA = Q/R_gas is the activation temperature (K).

The factor is never exactly zero (every law has a floor > 0): the plugin divides by it for
``hertz/material``. It is written in ``before_mechanics`` of every stagger iteration from the
temperatures theta^{L+1,K-1} (Algorithm 1, step 1), so the next mechanics pass feels them; no
LAMMPS re-setup is needed (the pair style forward-communicates the factor each step).
Needs the temperature field of ``sinter/thermal``; provides the effect ``softening`` and the
field ``d_stiffness``. Group membership is taken when the coupled run starts (static groups).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coupler import api
from coupler.arrays import gather
from coupler.errors import ScriptError
from fixes.base import SinterFix

PAIR_STYLE = "granular/soften"
WALL_STYLE = "wall/gran/soften"
# the paper's K_min / K_0 = 1e5 / 1e7 (docs/model.md sec. 7)
PAPER_KMIN_RATIO = 0.01


class ZohdiLaw:
    """s = max(1 - theta/theta*, kmin_ratio), capped at 1 (theta < 0 K cannot stiffen).

    The paper's softening K(theta) = max(K_0 (1 - theta/theta*), K_min) (docs/model.md sec. 2,
    the likely reading of its OCR) as a factor s = K/K_0. Called with temperatures (K), returns
    the factors (dimensionless, in [kmin_ratio, 1]).

    Parameters
    ----------
    theta_star : float
        theta*, the temperature (K) at which the unfloored stiffness reaches zero.
    kmin_ratio : float
        K_min / K_0, the floor of the factor (dimensionless, > 0).
    """

    def __init__(self, theta_star: float, kmin_ratio: float):
        self.theta_star, self.kmin_ratio = theta_star, kmin_ratio

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(1.0 - theta / self.theta_star, self.kmin_ratio, 1.0)

    def describe(self) -> dict:
        """The law and its parameters, for summary.json.

        Returns
        -------
        dict
            ``law`` ("zohdi"), ``theta_star`` (K), ``kmin_ratio``.
        """
        return {"law": "zohdi", "theta_star": self.theta_star, "kmin_ratio": self.kmin_ratio}


class TableLaw:
    """s linear between (T_k, F_k), constant beyond the ends (numpy.interp).

    Parameters
    ----------
    temperatures : array_like of float
        T_k (K), increasing.
    factors : array_like of float
        F_k, the factors at T_k (dimensionless, in (0, 1]).
    """

    def __init__(self, temperatures, factors):
        self.temperatures = np.asarray(temperatures, dtype=float)
        self.factors = np.asarray(factors, dtype=float)

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        return np.interp(theta, self.temperatures, self.factors)

    def describe(self) -> dict:
        """The law and its points, for summary.json.

        Returns
        -------
        dict
            ``law`` ("table"), ``temperatures`` (K) and ``factors`` as lists.
        """
        return {"law": "table", "temperatures": self.temperatures.tolist(), "factors": self.factors.tolist()}


class ArrheniusLaw:
    """s = clip(exp(TA (1/theta - 1/theta_ref)), kmin_ratio, 1).

    Parameters
    ----------
    theta_ref : float
        Temperature (K) up to which s = 1.
    activation : float
        TA = Q/R_gas, the activation temperature (K).
    kmin_ratio : float
        The floor of the factor (dimensionless, > 0).
    """

    def __init__(self, theta_ref: float, activation: float, kmin_ratio: float):
        self.theta_ref, self.activation, self.kmin_ratio = theta_ref, activation, kmin_ratio

    def __call__(self, theta: np.ndarray) -> np.ndarray:
        # theta -> 0 K: the exponent -> +inf, the factor is capped at 1 (no division warning)
        inverse = 1.0 / np.maximum(theta, 1e-300)
        exponent = np.minimum(self.activation * (inverse - 1.0 / self.theta_ref), 0.0)
        return np.clip(np.exp(exponent), self.kmin_ratio, 1.0)

    def describe(self) -> dict:
        """The law and its parameters, for summary.json.

        Returns
        -------
        dict
            ``law`` ("arrhenius"), ``theta_ref`` (K), ``activation`` (K), ``kmin_ratio``.
        """
        return {"law": "arrhenius", "theta_ref": self.theta_ref, "activation": self.activation,
                "kmin_ratio": self.kmin_ratio}



def _type_range(word: str, kw) -> tuple[int, int | None]:
    """LAMMPS type range N, I*J, *J, I*, * as (lo, hi) with hi None for open."""
    try:
        if "*" not in word:
            lo = hi = int(word)
        else:
            left, right = word.split("*", 1)
            lo = int(left) if left else 1
            hi = int(right) if right else None
    except ValueError:
        raise kw.error(f"type must be a type or a range I*J, got '{word}'") from None
    if lo < 1 or (hi is not None and hi < lo):
        raise kw.error(f"bad type range '{word}'")
    return lo, hi


def group_members_by_tag(engine, group: str) -> np.ndarray | None:
    """Boolean table indexed by atom tag: is the atom in ``group``? None for group all.

    Collective (the engine evaluates LAMMPS's ``gmask()`` for the local atoms).

    Parameters
    ----------
    engine : coupler.engine.Engine
        The LAMMPS gate (tags and group masks of the local atoms, the communicator).
    group : str
        A LAMMPS group name.

    Returns
    -------
    ndarray of bool or None
        ``table[tag]`` is True for atoms in the group (same on every rank); None for ``all``.
    """
    if group == "all":
        return None
    tags = gather(engine.comm, engine.tags())
    member = gather(engine.comm, engine.group_mask(group))
    table = np.zeros(int(tags.max()) + 1 if len(tags) else 1, dtype=bool)
    table[tags] = member
    return table


def in_group(table: np.ndarray | None, tags: np.ndarray) -> np.ndarray:
    """Membership of atoms with ``tags`` (atoms created after the table are outside).

    Parameters
    ----------
    table : ndarray of bool or None
        From :func:`group_members_by_tag`; None: every atom is inside.
    tags : ndarray of int
        LAMMPS atom IDs.

    Returns
    -------
    ndarray of bool
        One per tag.
    """
    if table is None:
        return np.ones(len(tags), dtype=bool)
    inside = tags < len(table)
    out = np.zeros(len(tags), dtype=bool)
    out[inside] = table[tags[inside]]
    return out


@dataclass
class SoftenParams:
    """The keywords of ``fix ID group sinter/soften`` (module docstring): the default law (a
    ZohdiLaw, TableLaw or ArrheniusLaw, or None) and the per-type laws ((lo, hi) type range, law).

    Parameters
    ----------
    default_law : ZohdiLaw, TableLaw, ArrheniusLaw or None
        The law for types without their own (``law ...``).
    type_laws : list of ((int, int or None), law)
        ``type N law ...`` overrides: the inclusive type range (hi None: up to ntypes) and its law.
    """

    default_law: object = None
    type_laws: list = field(default_factory=list)

    def validate(self, kw) -> None:
        """At least one law (raise through ``kw.error``)."""
        if self.default_law is None and not self.type_laws:
            raise kw.error("missing keyword law (zohdi, table or arrhenius)")


class SoftenFix(SinterFix):
    style = "soften"
    Params = SoftenParams
    provides = ("softening",)
    needs = ("temperature",)
    fields = ("stiffness",)
    feeds_mechanics = True
    needs_plugin = True     # an atom created in a pass gets factor 1 from the plugin's SINTER/INITIAL
    mask = api.SETUP | api.BEFORE_MECHANICS
    post_fields = (api.PostField("stiffness", "", "stiffness factor s"),)
    outputs = (api.Output("stiffness_factor_min", "", "smallest factor so far"), api.Output("softening_laws"))
    global_vector = (api.Global("factor_min", "", "smallest stiffness factor now"),
                     api.Global("factor_mean", "", "mean stiffness factor now"),
                     api.Global("factor_min_ever", "", "smallest stiffness factor so far"))
    hint = "fix ID all sinter/soften ..."
    #: (keyword, argument, physical dimension) of every number it reads (coupler/units.py)
    keyword_units = (("law zohdi", "theta_star", "temperature"), ("kmin_ratio", "R", "1"),
                     ("law table", "T", "temperature"), ("law table", "F", "1"),
                     ("law arrhenius", "theta_ref", "temperature"), ("activation", "TA", "temperature"))

    def parse(self, kw) -> None:
        p = self.params
        target = None
        while kw.more():
            word = kw.keyword()
            if word == "type":
                if target is not None:
                    raise kw.error("'type' must be followed by 'law ...'")
                target = _type_range(kw.next_word("type"), kw)
            elif word == "law":
                law = self._parse_law(kw)
                if target is None:
                    if p.default_law is not None:
                        raise kw.error("a second 'law' without 'type N' before it")
                    p.default_law = law
                else:
                    p.type_laws.append((target, law))
                    target = None
            else:
                raise kw.unknown(word)
        if target is not None:
            raise kw.error("'type' must be followed by 'law ...'")

    def init(self) -> None:
        self.members = None
        self.engine = None
        self.prepared = False
        self.min_factor = 1.0

    def _parse_law(self, kw):
        name = kw.choice("law", ("zohdi", "table", "arrhenius"))
        if name == "table":
            temps, factors = kw.table("law table")
            if min(factors) <= 0.0 or max(factors) > 1.0:
                raise kw.error("law table factors must lie in (0, 1] (a zero stiffness is not allowed)")
            return TableLaw(temps, factors)
        params = {"kmin_ratio": PAPER_KMIN_RATIO}
        allowed = ("theta_star", "kmin_ratio") if name == "zohdi" else ("theta_ref", "activation", "kmin_ratio")
        while kw.more() and kw.peek() in allowed:
            key = kw.keyword()
            if key == "kmin_ratio":
                params[key] = kw.float("kmin_ratio", 0.0, 1.0, low_open=True)
            elif key == "activation":
                params[key] = kw.float("activation", 0.0)
            else:
                params[key] = kw.float(key, 0.0, low_open=True)
        missing = [k for k in allowed if k not in params]
        if missing:
            raise kw.error(f"law {name} needs {' and '.join(missing)}")
        if name == "zohdi":
            return ZohdiLaw(params["theta_star"], params["kmin_ratio"])
        return ArrheniusLaw(params["theta_ref"], params["activation"], params["kmin_ratio"])

    def check(self, scene) -> None:
        for entry in scene.pair_styles:
            style, cmd = entry[0], entry[1]     # (style, Command, ...)
            if style != PAIR_STYLE:
                raise ScriptError(
                    f"fix {self.id} sinter/soften softens the contact stiffness, which pair_style "
                    f"{style or '(none)'} cannot read: use pair_style {PAIR_STYLE} (same pair_coeff "
                    f"keywords as granular, e.g. 'pair_coeff * * zohdi 1e7 0.5 2.0 damping "
                    f"coeff_restitution tangential linear_nohistory 1.0 0.1')", cmd.where)
        if not scene.pair_styles:
            raise self.error(f"softening needs pair_style {PAIR_STYLE} in the script")
        for wall_id, entry in scene.wall_fixes.items():
            style, cmd = entry[0], entry[1]     # (style, Command, ...)
            if style != WALL_STYLE:
                raise ScriptError(
                    f"fix {wall_id} {style} cannot read the softened stiffness of fix {self.id} "
                    f"sinter/soften: use fix {wall_id} ... {WALL_STYLE} (same model keywords)", cmd.where)

    # ---- the law ---------------------------------------------------------------------------
    def law_table(self, ntypes: int) -> list:
        """The law of each atom type 1..ntypes (index 0 unused).

        Parameters
        ----------
        ntypes : int
            The number of atom types of the box.

        Returns
        -------
        list
            ``ntypes + 1`` laws; a type without a law raises this fix's ScriptError.
        """
        laws = [self.default_law] * (ntypes + 1)
        for (lo, hi), law in self.type_laws:
            for t in range(lo, min(hi if hi is not None else ntypes, ntypes) + 1):
                laws[t] = law
        missing = [t for t in range(1, ntypes + 1) if laws[t] is None]
        if missing:
            raise self.error(f"no law for atom type {missing[0]} (give a default 'law ...' or 'type {missing[0]} law ...')")
        return laws

    def factor(self, theta: np.ndarray, types: np.ndarray) -> np.ndarray:
        """s_i in (0, 1] from theta_i (K) and the law of each atom's type; vectorised per law.

        Needs :meth:`prepare` first when per-type laws are given.

        Parameters
        ----------
        theta : ndarray of float
            Temperatures theta_i (K).
        types : ndarray of int
            LAMMPS atom types, one per theta.

        Returns
        -------
        ndarray of float
            The stiffness factors s_i = K(theta_i)/K_0 (dimensionless).
        """
        if not self.type_laws:
            return self.default_law(theta)
        s = np.ones(len(theta))
        law_of_type = np.asarray(self._law_index, dtype=np.int64)
        which = law_of_type[np.minimum(types, len(law_of_type) - 1)]
        for k, law in enumerate(self._distinct_laws):
            chosen = which == k
            if chosen.any():
                s[chosen] = law(theta[chosen])
        return s

    # ---- stages ----------------------------------------------------------------------------
    def declare(self, engine) -> None:
        self.engine = engine
        # fix property/atom starts at 0, which hertz/material would divide by
        if engine.natoms:
            engine.command("set group all d_stiffness 1.0")
        # an atom LAMMPS creates inside a pass (fix pour, fix deposit) would otherwise start with
        # whatever its slot held (a ghost's factor on more than one rank, 0 on one) until
        # new_atoms gives it 1 at the window's end (fixes/plugin/fix_sinter_initial.h)
        engine.command(f"fix {self.id}_initial all SINTER/INITIAL d_stiffness 1.0")

    def setup(self, ctx) -> None:
        self.prepare(ctx.engine)
        self.write_factors(ctx.engine)

    def prepare(self, eng) -> None:
        """Law per type and group membership (collective). A run resumed from a checkpoint does
        not call setup(): the first before_mechanics does this then.

        Parameters
        ----------
        eng : coupler.engine.Engine
            The LAMMPS gate (number of types, group masks).
        """
        ntypes = eng.ntypes
        laws = self.law_table(ntypes)
        self._distinct_laws = list({id(law): law for law in laws[1:]}.values())
        index = {id(law): k for k, law in enumerate(self._distinct_laws)}
        self._law_index = [0] + [index[id(law)] for law in laws[1:]]
        self.members = group_members_by_tag(eng, self.group)
        self.prepared = True

    def before_mechanics(self, ctx) -> None:
        if not self.prepared:
            self.prepare(ctx.engine)
        self.write_factors(ctx.engine)

    def write_factors(self, eng) -> None:
        """Write s_i of the local atoms to ``d_stiffness`` from their ``d_temperature`` (K);
        atoms outside the group get 1. Keeps the smallest factor seen (``min_factor``).

        Parameters
        ----------
        eng : coupler.engine.Engine
            The LAMMPS gate (per-atom fields, types, tags).
        """
        tags = eng.tags()
        s = self.factor(np.asarray(eng.field("temperature"), dtype=float), eng.atoms("type"))
        if self.members is not None:
            s = np.where(in_group(self.members, tags), s, 1.0)
        eng.field("stiffness")[...] = s
        if len(s):
            self.min_factor = min(self.min_factor, float(s.min()))

    def mechanics_inputs(self):
        """Factors ordered by atom tag (with the tags), so a re-sort of LAMMPS's local atoms
        between iterations does not count as a change."""
        eng = self.engine
        order = eng.tag_order()   # one sort while LAMMPS keeps its local order (the window's passes)
        known = getattr(self, "_sorted_tags", None)
        if known is None or known[0] is not order:
            known = self._sorted_tags = (order, eng.tags()[order].astype(float))
        return np.stack([known[1], eng.field("stiffness")[order]])

    def state(self) -> dict:
        # the factors themselves are LAMMPS per-atom data (d_stiffness), saved in its restart file
        return {"min_factor": self.min_factor}

    def load_state(self, state: dict) -> None:
        self.min_factor = float(state["min_factor"])

    def global_values(self, ctx) -> dict:
        from mpi4py import MPI

        eng = ctx.engine
        s = np.asarray(eng.field("stiffness"), dtype=float)
        lowest = eng.comm.allreduce(float(s.min()) if len(s) else np.inf, op=MPI.MIN)
        total = eng.comm.allreduce(float(s.sum()), op=MPI.SUM)
        return {"factor_min": lowest if np.isfinite(lowest) else float("nan"),
                "factor_mean": total / eng.natoms if eng.natoms else float("nan"),
                "factor_min_ever": self.min_factor}

    def new_atoms(self, ctx, tags) -> None:
        """New particles start with the factor 1 (until their temperature is read); group
        membership is read again."""
        eng = ctx.engine
        eng.field("stiffness")[np.isin(eng.tags(), tags)] = 1.0
        if getattr(self, "prepared", False):
            self.members = group_members_by_tag(eng, self.group)

    def summary(self) -> dict:
        out = {"stiffness_factor_min": self.min_factor}
        out["softening_laws"] = {"default": self.default_law.describe() if self.default_law else None,
                                 "types": [{"types": list(r), **law.describe()} for r, law in self.type_laws]}
        return out
