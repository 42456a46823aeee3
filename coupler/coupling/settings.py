"""``sinter/stagger keyword value ...``: the coupling settings, kept apart from the physics.

The scheme and the acceleration are named separately (as preCICE does):

- ``scheme explicit`` (one pass per window, "loose" coupling) | ``implicit`` (iterate until the
  measures of eq 47 are below TOL, the paper's Algorithm 1);
- ``acceleration none`` (plain fixed point, the paper's) | ``constant`` | ``aitken`` | ``iqn-ils``
  (coupler/coupling/acceleration.py);
- ``predictor none`` (the paper's: a window's first iterate is the accepted state) | ``linear`` |
  ``quadratic`` | ``cubic`` (extrapolated from the accepted windows, tested at K = 1;
  coupler/coupling/predictor.py).

Aliases kept from earlier versions: ``scheme loose`` = explicit; ``scheme fixed-point`` =
implicit (with the acceleration given, default none); ``scheme aitken`` = implicit, acceleration
aitken. ``scheme explicit`` (or loose) sets the acceleration and the predictor to none: one pass
has nothing to accelerate, and no first iterate to test.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from coupler.coupling.acceleration import ACCELERATIONS
from coupler.coupling.predictor import PREDICTORS
from coupler.errors import Where
from coupler.keywords import Keywords

#: scheme names -> (scheme, acceleration; None keeps the acceleration given)
SCHEME_ALIASES = {"explicit": ("explicit", "none"), "implicit": ("implicit", None),
                  "loose": ("explicit", "none"), "fixed-point": ("implicit", None),
                  "aitken": ("implicit", "aitken")}
DEFAULT_TOL = 5e-4   # the paper's TOL (docs/model.md sec. 7)


#: (keyword, argument, physical dimension) of every number sinter/stagger reads (coupler/units.py)
KEYWORD_UNITS = (("dt dt_max dt_min", "DT", "time"), ("tol tol_NAME", "TOL", "1"), ("iterations", "K_d", "1"),
                 ("phi growth relax filter", "", "1"), ("reuse", "N", "1"))


@dataclass
class StaggerSettings:
    """``sinter/stagger keyword value ...`` (all times in the script's time unit, s for SI).

    scheme        explicit | implicit (the paper's); aliases loose, fixed-point, aitken
    acceleration  none (the paper's) | constant | aitken | iqn-ils
    predictor     none (the paper's) | linear | quadratic | cubic: the first iterate of a window
    early_reject  no (the paper's: reject at K_d) | yes: reject when Z_K cannot reach 1 by K_d
                  at the two-step rate it shows (coupler/coupling/controller.py)
    exact_repeat  yes (default) | no: when what the mechanics reads (stiffness factors, bond set)
                  is bitwise the same after iteration K as in pass K, iteration K+1 would repeat
                  pass K exactly: it is not run but inferred (coupler/coupling/loop.py); so is
                  the rest of a window whose iterations alternate bitwise between two states
                  without reaching TOL (rejected at K_d as without it); no runs every pass of
                  Algorithm 1
    tol           TOL of every converged field (paper: 5e-4); ``tol_NAME`` sets one: ``tol_r``
                  positions, ``tol_theta`` temperatures, ``tol_NAME`` a field a fix converges
    iterations    K_d, target iterations per window (paper: 10)
    dt            initial coupling window (paper: 0.005 s); default dt_max
    dt_max        upper bound of the window (paper: 0.005 s); default: the script's timestep
    dt_min        below this the run stops with a diagnostic (default dt_max * 1e-6)
    phi           trapezoidal parameter of the thermal update, eq 36 (paper: 0.5)
    current       accepted (the paper: J updated after convergence) | iteration (inside K loop)
    growth        largest enlargement of dt per accepted window (default 2; the paper: none)
    relax         omega: constant relaxation, Aitken's and IQN-ILS's first factor (default 0.5)
    reuse         IQN-ILS: accepted windows whose columns are reused (default 0)
    filter        IQN-ILS: QR2 filter limit for near-dependent columns (default 1e-2)

    Parameters
    ----------
    scheme : str
        "explicit" or "implicit" (aliases resolved by :meth:`parse`).
    acceleration : str
        "none", "constant", "aitken" or "iqn-ils".
    predictor : str
        "none", "linear", "quadratic" or "cubic".
    early_reject : bool
        Reject a window whose iteration cannot reach TOL by K_d at its rate.
    exact_repeat : bool
        Infer an iteration that would repeat the previous pass bitwise instead of running it.
    tol : float
        TOL of every converged field (dimensionless, eq 47-48).
    tolerances : dict of str to float
        Per-measure TOL (``tol_NAME``).
    iterations : int
        K_d (eq 49).
    dt, dt_max, dt_min : float or None
        Initial, largest and smallest coupling window (s).
    phi : float
        Trapezoidal parameter of eq 36 (dimensionless, 0..1).
    current : str
        "accepted" or "iteration".
    growth : float
        Largest window enlargement per accepted window (dimensionless).
    relax : float
        omega (dimensionless).
    reuse : int
        IQN-ILS windows reused.
    filter : float
        IQN-ILS QR2 filter limit (dimensionless).
    where : Where, optional
        The ``sinter/stagger`` line.
    """

    scheme: str = "implicit"
    acceleration: str = "none"
    predictor: str = "none"
    early_reject: bool = False
    exact_repeat: bool = True
    tol: float = DEFAULT_TOL
    tolerances: dict = field(default_factory=dict)   # NAME -> TOL of tol_NAME
    iterations: int = 10
    dt: float | None = None
    dt_max: float | None = None
    dt_min: float | None = None
    phi: float = 0.5
    current: str = "accepted"
    growth: float = 2.0
    relax: float = 0.5
    reuse: int = 0
    filter: float = 1e-2
    where: Where | None = None

    @property
    def implicit(self) -> bool:
        return self.scheme == "implicit"

    def tolerance(self, name: str) -> float:
        """TOL of the measure ``name`` (``r``, ``theta``, ...).

        Parameters
        ----------
        name : str
            The measure's name.

        Returns
        -------
        float
        """
        return self.tolerances.get(name, self.tol)

    @property
    def tol_r(self) -> float:
        return self.tolerance("r")

    @property
    def tol_theta(self) -> float:
        return self.tolerance("theta")

    @classmethod
    def parse(cls, args, where: Where) -> "StaggerSettings":
        """Read ``sinter/stagger`` keywords.

        Parameters
        ----------
        args : list of str
            The words after ``sinter/stagger``.
        where : Where
            The script line, for errors.

        Returns
        -------
        StaggerSettings
        """
        s = cls(where=where)
        kw = Keywords(args, where, "sinter/stagger")
        while kw.more():
            word = kw.keyword()
            if word == "scheme":
                name = kw.choice("scheme", tuple(SCHEME_ALIASES))
                s.scheme, acceleration = SCHEME_ALIASES[name]
                s.acceleration = acceleration or s.acceleration
                if not s.implicit:   # one pass per window: no iterate to predict and test
                    s.predictor = "none"
            elif word == "acceleration":
                s.acceleration = kw.choice("acceleration", ACCELERATIONS)
            elif word == "predictor":
                s.predictor = kw.choice("predictor", tuple(PREDICTORS))
            elif word == "early_reject":
                s.early_reject = kw.choice("early_reject", ("yes", "no")) == "yes"
            elif word == "exact_repeat":
                s.exact_repeat = kw.choice("exact_repeat", ("yes", "no")) == "yes"
            elif word == "tol":
                s.tol = kw.float("tol", 0.0, low_open=True)
                s.tolerances.clear()
            elif word.startswith("tol_") and len(word) > 4:
                s.tolerances[word[4:]] = kw.float(word, 0.0, low_open=True)
            elif word == "iterations":
                s.iterations = kw.int("iterations", 1)
            elif word in ("dt", "dt_max", "dt_min"):
                setattr(s, word, kw.float(word, 0.0, low_open=True))
            elif word == "phi":
                s.phi = kw.float("phi", 0.0, 1.0)
            elif word == "current":
                s.current = kw.choice("current", ("accepted", "iteration"))
            elif word == "growth":
                s.growth = kw.float("growth", 1.0)
            elif word == "relax":
                s.relax = kw.float("relax", 0.0, 1.0, low_open=True)
            elif word == "reuse":
                s.reuse = kw.int("reuse", 0)
            elif word == "filter":
                s.filter = kw.float("filter", 0.0, 1.0, low_open=True)
            else:
                raise kw.unknown(word)
        if s.dt_max is not None and s.dt is not None and s.dt > s.dt_max:
            raise kw.error(f"dt {s.dt:g} exceeds dt_max {s.dt_max:g}")
        if s.dt_min is not None and s.dt_max is not None and s.dt_min > s.dt_max:
            raise kw.error(f"dt_min {s.dt_min:g} exceeds dt_max {s.dt_max:g}")
        if not s.implicit and s.acceleration != "none":
            raise kw.error(f"acceleration {s.acceleration} needs scheme implicit (an explicit scheme "
                           "makes one pass per window)")
        if not s.implicit and s.predictor != "none":
            raise kw.error(f"predictor {s.predictor} needs scheme implicit (an explicit scheme makes one "
                           "pass per window: there is no first iterate to test)")
        return s

    def check_names(self, names) -> None:
        """Refuse a ``tol_NAME`` that no converged field has (``names``: r, theta, ...).

        Parameters
        ----------
        names : sequence of str
            The converged measures.
        """
        from coupler.errors import ScriptError

        unknown = sorted(set(self.tolerances) - set(names))
        if unknown:
            raise ScriptError(f"sinter/stagger: tol_{unknown[0]}: no field '{unknown[0]}' is converged "
                              f"(converged: {', '.join(names)})", self.where)

    def as_dict(self) -> dict:
        """The settings as summary.json records them.

        Returns
        -------
        dict
            Keyword -> value (``tol_r`` and ``tol_theta`` always present; times in s).
        """
        out = {"scheme": self.scheme, "acceleration": self.acceleration, "predictor": self.predictor,
               "early_reject": self.early_reject, "exact_repeat": self.exact_repeat, "tol": self.tol}
        out.update({f"tol_{name}": value for name, value in self.tolerances.items()})
        out.setdefault("tol_r", self.tol_r)
        out.setdefault("tol_theta", self.tol_theta)
        for key in ("iterations", "dt", "dt_max", "dt_min", "phi", "current", "growth", "relax", "reuse", "filter"):
            out[key] = getattr(self, key)
        return out
