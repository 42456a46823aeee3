"""The settings of ``sinter study accuracy``: scenes, couplings, the window x TOL x coupling ladder,
the reference and its check, and the round-off perturbed runs of the noise floor.

Everything the study varies is data: a new coupling scheme or acceleration is one line in
COUPLINGS (the ``-var`` values a script reads, lammps_inputs/zohdi2014_stagger.in), a new scene one
line in SCENES.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from coupler.inputs import CODE_ROOT, bundled_inputs   # the clone or the installed package

DEFAULT_SCRIPT = bundled_inputs() / "in.study_bed"

# The study's scene, lammps_inputs/in.study_bed (docs/accuracy.md says why not in.zohdi2014: its pour
# and deep compaction are chaotic, a reference there cannot be converged): 88 of the paper's
# particles pre-packed as an fcc lattice between the electrodes, the platen pressing down at 0.5 m/s
# for 0.1 s, then holding 0.05 s (its contacts stay closed), all effects (current, heat, softening,
# bonds). The electrodes carry different currents (J* 8e3 at the bottom, 3e3 at the platen; the
# paper: 1e5 on both): with equal currents every particle's current is J* whatever the contacts
# (eq 42's maximum principle), so the Joule heat cannot depend on the mechanics and the temperature
# curves measured nothing of the coupling (errors ~1e-7, measured); with unequal ones the current
# divides by the contact areas. Walls at 400 K instead of 1000 K: at the paper's values the bed
# reaches ~6000 K in 0.05 s, softens to K_min and collapses (measured). The bed heats from 300 K to
# a mean of ~420 K (max ~500 K), its stiffness factor falls from 0.4 to ~0.01 at the hottest, 150 of
# its 352 contacts bond. ~0.5 s of CPU at the paper's window. --quick runs the same scene.
SCENE_VARIABLES = [["effects", "full"], ["electrode_current", "8e3"], ["platen_current", "3e3"],
                   ["wall_temperature", "400"], ["press_velocity", "0.5"], ["press_time", "0.1"], ["hold_time", "0.05"]]
QUICK_SCENE_VARIABLES = SCENE_VARIABLES

# Scenes of the ladder. "paper": the electrified walls impose their temperature on every particle
# touching them (Fig. 5): the temperature is a discontinuous function of the positions (a particle
# flips to the wall temperature as its wall contact closes, and the contact is seen only at a
# window's end). "conducting walls": the same scene with walls that conduct heat (conductance
# ~ contact area, continuous in the positions). In the study's scene no electrode contact opens or
# closes, so neither rule switches anything; the "contact event" scene starts the platen EVENT_GAP
# above the bed (in.study_bed's platen_gap): it meets the top plane during the run, the current
# switches on and the top plane switches to the wall temperature at the end of the window in which
# the contact closed: the discontinuity, and the order it costs, measured. The same event with
# conducting walls separates the current's switch from the wall rule's.
EVENT_GAP = "0.015"   # m: the platen (0.5 m/s) meets the sagging bed at ~0.03 s
SCENES = {"paper": [], "conducting walls": [["wall_condition", "conduct"]],
          "paper, contact event": [["platen_gap", EVENT_GAP]],
          "conducting walls, contact event": [["wall_condition", "conduct"], ["platen_gap", EVENT_GAP]]}
# the contact-event scenes run the reference, its check, fixed-point's window ladder at the tight
# TOL, one step run and one round-off run (what the orders need); with conducting walls only the
# current switches at the event (their heat flows through the contact area, which grows from 0)
EVENT_SCENES = ("paper, contact event", "conducting walls, contact event")
QUICK_SCENES = ("paper", "conducting walls", "paper, contact event")


class StudyInputError(ValueError):
    """The study cannot run on this script or these arguments (exit status 2)."""


@dataclass(frozen=True)
class Coupling:
    """One value of the coupling axis: the ``-var`` settings that select it, and whether TOL
    matters to it (loose coupling does one pass per window whatever TOL says).

    Parameters
    ----------
    name : str
    variables : tuple of (str, str)
        The ``-var`` settings.
    uses_tol : bool
    """

    name: str
    variables: tuple = ()
    uses_tol: bool = True


# The coupling axis. A scheme, acceleration or predictor is one line here: the -var values that
# select it in lammps_inputs/zohdi2014_stagger.in. A coupling whose variables the script does not
# read (an unread -var would silently run the script's own coupling under this name) is left out of
# the study, and the study says so: "predictor linear" (issue 16b's ``sinter/stagger ... predictor
# linear``) runs once the script reads ``stagger_predictor``.
COUPLINGS = [
    Coupling("loose", (("stagger_scheme", "loose"),), uses_tol=False),
    Coupling("fixed-point", (("stagger_scheme", "fixed-point"),)),
    Coupling("aitken", (("stagger_scheme", "aitken"),)),
    Coupling("iqn-ils", (("stagger_scheme", "fixed-point"), ("stagger_acceleration", "iqn-ils"))),
    Coupling("predictor linear", (("stagger_scheme", "fixed-point"), ("stagger_predictor", "linear"))),
    Coupling("predictor cubic", (("stagger_scheme", "fixed-point"), ("stagger_predictor", "cubic"))),
]
# what the paper's Algorithm 1 needs said explicitly once a script offers more: set on every run of
# a script that reads it (a coupling's own value wins), e.g. a scene whose default stagger runs a
# predictor (issue 16b)
PAPER_DEFAULTS = (("stagger_predictor", "none"),)
# what every setting sets: a script must read these for the study to mean anything
SETTING_VARIABLES = ("stagger_tol", "stagger_dt_max")
COUPLING = {c.name: c for c in COUPLINGS}

PAPER_COUPLING, PAPER_TOL, PAPER_WINDOW = "fixed-point", 5e-4, 0.005   # docs/model.md sec. 7
# s, the window (dt_max) ladder, coarsest first (twice the paper's window down to an eighth of it).
WINDOWS = (1e-2, 5e-3, 2.5e-3, 1.25e-3, 6.25e-4)
QUICK_WINDOWS = (1e-2, 5e-3)                        # --quick: its reference is cheap
TOLS = (1e-2, 5e-4, 1e-8)                           # the TOL ladder, loosest first (5e-4: the paper's)
QUICK_TOLS = (1e-2, 5e-4, 1e-8)
TIGHT_TOL = 1e-8
# the couplings whose window ladder runs in both scenes (the others: at the paper's window only
# with conducting walls)
FULL_LADDER = ("fixed-point", "loose", "predictor linear", "predictor cubic")
# the reference: a window this many times below the smallest rung, and its check at half that window
# (the same mechanics step). 8, not the minimum of 4: at 4 the max temperature curve's own
# error was 0.37 of the smallest rung's (the other observables' 0.17; measured)
REFERENCE_FACTOR = 8

# ---- the mechanics step (s) ---------------------------------------------------------------------
# The script's step is its contact time / steps_per_contact (zohdi2014_material.in, default 20:
# 2.29e-4 s); a window of W s runs ceil(W / step) steps of W / ceil(W / step). With the scene's step
# no window of the ladder is a whole number of steps, so the ladder's windows would change the
# step too (2.08e-4 to 2.27e-4 s) and the reference another (1.56e-4 s): the step's error would
# hide in the window's. The study therefore sets the step itself, through steps_per_contact, to a
# power-of-two fraction of the reference's window: every window of every run is a whole number of
# steps and a window ladder changes the window alone. The default (the paper's settings) keeps the
# scene's own step; its log gives the script's step at the default steps_per_contact, from which
# every other run's steps_per_contact follows (the step is proportional to 1/steps_per_contact).
STEP_VARIABLE = "steps_per_contact"
# the ladders' step: the reference's and its check's (one step per window of the check)
RUNG_STEP = 3.90625e-5
QUICK_RUNG_STEP = 3.125e-4
# the step ladder: at the paper's window, coarsest first (the rungs' step is its finest)
STEPS = (6.25e-4, 3.125e-4, 1.5625e-4, 7.8125e-5)
QUICK_STEPS = (6.25e-4,)
# a target error t is certifiable for an observable only where the reference's own error and the
# noise floor are both at most t / 3 (what "small" means); a setting meets it when its error against
# the reference plus the reference's own error is at most t
SMALL = 1.0 / 3.0
# a relative error at or below this is round-off (1e4 ulps), not an error of a setting: the
# reference ratio leaves it out
ROUND_OFF_ERROR = 1e-12
# round-off: the initial state is changed by this relative amount (~60 ulp of a coordinate)
ROUND_OFF = 1e-14


@dataclass(frozen=True)
class StepScale:
    """The script's mechanics step at its own ``steps_per_contact``: a run's step follows from it.

    Parameters
    ----------
    steps_per_contact : float
        The script's value (dimensionless).
    step : float
        Its mechanics step there (s), from the log of the run that kept it.
    """

    steps_per_contact: float
    step: float

    def value_for(self, step: float) -> str:
        """The ``-var steps_per_contact`` that gives the mechanics step ``step`` (s).

        Parameters
        ----------
        step : float
            s.

        Returns
        -------
        str
        """
        return repr(self.steps_per_contact * self.step / step)


@dataclass(frozen=True)
class Perturbation:
    """A change of the initial state by a relative ``size`` of one scene variable.

    Parameters
    ----------
    name : str
    variable : str
        The scene variable (e.g. initial_temperature).
    size : float
        Relative change (dimensionless).
    """

    name: str
    variable: str
    size: float


# positions: create_atoms random places atoms at lo + u (hi - lo) of the insertion region, so a
# relative change of the box width moves every initial position by ~size x 0.3 m; temperature:
# the initial temperature of every particle.
NOISE_PERTURBATIONS = [Perturbation("positions", "box_half_width", ROUND_OFF),
                       Perturbation("temperature", "initial_temperature", ROUND_OFF)]
# not a floor: how a perturbation the size of a coarse run's truncation error grows (reported)
SENSITIVITY_PERTURBATION = Perturbation("positions 1e-6", "box_half_width", 1e-6)


@dataclass(frozen=True)
class Setting:
    """One run of the study. ``role``: reference | check | ladder | step | noise | sensitivity
    (``step``: a run of the step ladder, at the paper's window).

    Parameters
    ----------
    scene : str
    coupling : str
        A Coupling's name.
    tol : float
        TOL (dimensionless, eq 47-48).
    dt_max : float
        The largest coupling window (s).
    role : str
    perturbation : Perturbation, optional
    step : float, optional
        The mechanics step (s); None: the script's own.
    """

    scene: str
    coupling: str
    tol: float
    dt_max: float
    role: str = "ladder"
    perturbation: Perturbation | None = None
    step: float | None = None

    @property
    def name(self) -> str:
        tol = f" tol {self.tol:g}" if COUPLING[self.coupling].uses_tol else ""
        step = f" step {self.step:g}" if self.step is not None else " scene's step"
        base = f"{self.scene} {self.coupling}{tol} window {self.dt_max:g}{step}"
        if self.role in ("reference", "check"):
            return f"{self.scene} {self.role} ({self.coupling}{tol} window {self.dt_max:g}{step})"
        if self.perturbation is not None:
            return f"{base} perturbed {self.perturbation.name}"
        return base

    @property
    def is_default(self) -> bool:
        """The project's default: the paper's settings and walls, the scene's own step."""
        return (self.role == "ladder" and self.scene == "paper" and self.coupling == PAPER_COUPLING
                and self.tol == PAPER_TOL and self.dt_max == PAPER_WINDOW and self.step is None)

    def variables(self, base: list[list[str]], scale: StepScale | None = None) -> list[list[str]]:
        """``-var`` list of this run: the scene's, then the coupling's, the step, TOL and window.

        Parameters
        ----------
        base : list of list of str
            The scene's ``-var`` list.
        scale : StepScale, optional
            How steps_per_contact sets the step (needed when ``step`` is set).

        Returns
        -------
        list of list of str
        """
        out = [list(v) for v in base] + [list(v) for v in SCENES[self.scene]]
        if self.perturbation is not None:
            out = perturb(out, self.perturbation)
        own = COUPLING[self.coupling].variables
        out = [v for v in out if v[0] not in {name for name, _ in own}] + [list(v) for v in own]
        if self.step is not None:
            if scale is None:
                raise ValueError(f"{self.name}: the step needs the script's step at its own {STEP_VARIABLE}")
            out = [v for v in out if v[0] != STEP_VARIABLE] + [[STEP_VARIABLE, scale.value_for(self.step)]]
        return out + [["stagger_tol", f"{self.tol:g}"], ["stagger_dt_max", f"{self.dt_max:g}"]]


def perturb(variables: list[list[str]], p: Perturbation) -> list[list[str]]:
    """The variables with ``p.variable`` scaled by 1 + p.size (it must be set, as a number).

    Parameters
    ----------
    variables : list of list of str
    p : Perturbation

    Returns
    -------
    list of list of str
    """
    values = {v[0]: v[1] for v in variables}
    # the scene's own defaults: zohdi2014_effects_electric.in; in.study_bed's side walls at the
    # lattice's width, (2 sqrt(2) + 1) R (1 - prestrain) with R 0.075 m, 2 cells, prestrain 0.08
    defaults = {"initial_temperature": "300.0",
                "box_half_width": repr((2.0 * 2.0 ** 0.5 + 1.0) * 0.075 * (1.0 - 0.08))}
    value = float(values.get(p.variable, defaults.get(p.variable, "nan")))
    if value != value:
        raise ValueError(f"perturbation {p.name}: -var {p.variable} is not set")
    return [v for v in variables if v[0] != p.variable] + [[p.variable, repr(value * (1.0 + p.size))]]


@dataclass
class Ladder:
    """The study's runs, in the order they are run.

    Parameters
    ----------
    windows : tuple of float
        The window ladder (s).
    tols : tuple of float
        The TOL ladder.
    scenes : tuple of str
        The scenes (SCENES keys) the study runs.
    settings : list of Setting
    failed : list of (Setting, str)
        Ladder runs that failed, and why.
    left_out : list of str
        Couplings the script does not offer.
    """

    windows: tuple
    tols: tuple
    scenes: tuple = tuple(SCENES)
    settings: list = field(default_factory=list)
    failed: list = field(default_factory=list)    # [(Setting, why)] of ladder runs that failed
    left_out: list = field(default_factory=list)  # couplings the script does not offer

    def references(self, scene: str) -> tuple[Setting, Setting]:
        """The reference run of ``scene`` and its check run.

        Parameters
        ----------
        scene : str

        Returns
        -------
        (Setting, Setting)
        """
        ref = next(s for s in self.settings if s.scene == scene and s.role == "reference")
        check = next(s for s in self.settings if s.scene == scene and s.role == "check")
        return ref, check


def build_ladder(quick: bool = False, couplings=None, steps: bool = True, scenes=None) -> Ladder:
    """The study's runs, the default first (its log gives the script's step). Per scene: the
    reference and its check; the window ladder of every coupling at the tight TOL; the TOL ladder
    of fixed-point at the paper's window; the step ladder (fixed-point, tight TOL, the paper's
    window); the noise runs at the second-finest rung. The paper's scene also: the window ladder of
    fixed-point at the paper's TOL, every coupling at the paper's TOL at the paper's window, and
    the sensitivity run. ``--quick``: two windows, a few runs. Every run but the default runs at the
    rungs' step (the reference's and its check's), or at a step of the step ladder.

    Parameters
    ----------
    quick : bool
        The small ladder of ``--quick``.
    couplings : list of str, optional
        Names from COUPLINGS (default: all).
    steps : bool
        Whether the study sets the mechanics step (the script reads steps_per_contact); without
        it every run keeps the script's step and there is no step ladder.
    scenes : sequence of str, optional
        SCENES keys (default: all, or QUICK_SCENES with ``quick``).

    Returns
    -------
    Ladder
    """
    windows, tols = (QUICK_WINDOWS, QUICK_TOLS) if quick else (WINDOWS, TOLS)
    rung_step = (QUICK_RUNG_STEP if quick else RUNG_STEP) if steps else None
    step_ladder = (QUICK_STEPS if quick else STEPS) if steps else ()
    # fixed-point always: the reference, its check, the default and the noise runs use it
    names = list(dict.fromkeys(["fixed-point", *(couplings or [c.name for c in COUPLINGS])]))
    chosen = QUICK_SCENES if quick else tuple(SCENES)
    ladder = Ladder(windows, tols, tuple(s for s in chosen if scenes is None or s in scenes))
    seen = set()

    def add(scene, coupling, tol, h, role="ladder", perturbation=None, step=rung_step) -> None:
        if coupling not in names and role == "ladder":
            return
        setting = Setting(scene, coupling, tol if COUPLING[coupling].uses_tol else PAPER_TOL, h, role, perturbation, step)
        if setting.name not in seen:
            seen.add(setting.name)
            ladder.settings.append(setting)

    add("paper", PAPER_COUPLING, PAPER_TOL, PAPER_WINDOW, step=None)   # the default, first
    h_ref = min(windows) / REFERENCE_FACTOR
    noise_window = sorted(windows)[1]
    for scene in ladder.scenes:
        add(scene, "fixed-point", TIGHT_TOL, h_ref, role="reference")
        # the check halves the window alone: the rungs share the reference's step, so the step's own
        # error is no part of the errors the window ladder reports (it is estimated apart, from the
        # step ladder: core.results); halving the step too made it dominate the check (measured:
        # 2/3 of the self-error in the mean temperature, the finest rung then only 2x above it)
        add(scene, "fixed-point", TIGHT_TOL, h_ref / 2, role="check")
        if scene in EVENT_SCENES:
            for h in windows:
                add(scene, "fixed-point", TIGHT_TOL, h)
            # the step's own error of the rungs (and the reference): the finest step ladder point
            for step in step_ladder[-1:]:
                add(scene, "fixed-point", TIGHT_TOL, PAPER_WINDOW, role="step", step=step)
            add(scene, "fixed-point", TIGHT_TOL, noise_window, role="noise", perturbation=NOISE_PERTURBATIONS[0])
            continue
        for coupling in names:
            if quick:   # the smoke test: every kind of row, few runs (fixed-point's window ladder)
                if coupling == "fixed-point":
                    for h in windows:
                        add(scene, coupling, TIGHT_TOL, h)
                elif scene == "paper" or coupling == "loose":
                    add(scene, coupling, TIGHT_TOL, PAPER_WINDOW)
                continue
            # conducting walls (for time): the accelerations at the paper's window only
            for h in windows if (scene == "paper" or coupling in FULL_LADDER) else (PAPER_WINDOW,):
                add(scene, coupling, TIGHT_TOL, h)
        if scene == "paper" and not quick:
            for h in windows:
                add(scene, "fixed-point", PAPER_TOL, h)
            for coupling in names:
                add(scene, coupling, PAPER_TOL, PAPER_WINDOW)
        for tol in tols:
            add(scene, "fixed-point", tol, PAPER_WINDOW)
        for step in step_ladder:
            add(scene, "fixed-point", TIGHT_TOL, PAPER_WINDOW, role="step", step=step)
        for p in NOISE_PERTURBATIONS[:1] if quick and scene != "paper" else NOISE_PERTURBATIONS:
            add(scene, "fixed-point", TIGHT_TOL, noise_window, role="noise", perturbation=p)
        if not quick and scene == "paper":
            add(scene, "fixed-point", TIGHT_TOL, noise_window, role="sensitivity", perturbation=SENSITIVITY_PERTURBATION)
    return ladder


def noise_base(setting: Setting) -> Setting:
    """The unperturbed ladder run a noise or sensitivity run is compared with.

    Parameters
    ----------
    setting : Setting

    Returns
    -------
    Setting
    """
    return Setting(setting.scene, setting.coupling, setting.tol, setting.dt_max, step=setting.step)
