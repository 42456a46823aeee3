"""``sinter study accuracy``: what accuracy costs in time (issue 22).

Runs one scene (default lammps_inputs/in.study_bed, a pre-packed bed whose trajectory is smooth in
the settings: docs/accuracy.md) under a ladder of coupling settings -- window size (dt_max) x TOL x
coupling scheme, for the paper's walls and for conducting walls, each also with a contact event
(the platen meets the bed during the run) -- and a ladder of the mechanics step, one ``sinter
run`` after the other (serially: each cost measured alone), and measures every run against a checked
reference. The study sets the mechanics step (``-var steps_per_contact``) so that every window is a
whole number of steps: a window ladder changes the window alone, the step ladder the step alone.

Modules: ladder (scenes, couplings, steps, settings: data), runs (one real ``sinter run`` and
reading it back), measures (the observables and their relative errors), orders (observed order,
the cheapest setting per target error), core (the study), report (results.csv, the terminal
table), readme (the README section), figure (error against cost), cli.

results.csv holds one measured number per row; ``kind`` says which:

run              one per run: its cost (cpu_seconds, the measure; relative_cost = over the default's;
                 wall_seconds; LAMMPS steps, windows, iterations, rejections, energy_residual), the
                 step it was set to (``step``; empty: the scene's own) and its mean step (mechanics_step)
error            a ladder or step-ladder run's relative error in one observable against the reference
reference error  the reference's own error, by role: ``window`` the reference against its check
                 (half its window, the same step), ``step`` halving the rungs' step at the paper's
                 window (the step ladder's finest pair: a bound on the step's error for an order
                 >= 1), ``total`` their sum
reference ratio  the reference's own error in the window over the smallest error of the window
                 ladders (value; that smallest error in ``quality``): small means <= ladder.SMALL (1/3)
divergence       the reference against its check over time: RMS distance of the same atoms over
                 the mean radius at every trajectory frame (``time``, s)
noise            a round-off perturbed run against the same setting unperturbed
noise floor      per observable, the largest ``noise`` value
sensitivity      a 1e-6 perturbed run against the same setting unperturbed (not a floor)
order            observed order in the window size of one window ladder (its step fixed): value,
                 R^2 (quality), rungs used (points)
order step       the order from two neighbouring rungs
step order       observed order in the mechanics step of the step ladder (the paper's window fixed),
                 each run against the finest step's run at that window
effect           at the paper's window: halving the window (role ``window``) or halving the step
                 (role ``step``), the coarser run against the finer (which discretisation dominates)
failed           a ladder run that stopped (note: why); it has no errors
target           the cheapest run whose error + the reference's own (total) error <= target, where
                 that error and the noise floor are <= target / 3 (note: else why not)
study            the study's own wall time and settings (note)

No ladder run is compared with a run of its own window sequence: the reference's window is 4x
below the smallest rung.
"""
from coupler.study.cli import cli

__all__ = ["cli"]
