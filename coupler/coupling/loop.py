"""One coupling window, iterated until the fields agree: the paper's Algorithm 1 (docs/model.md
sec. 6) with a window of n >= 1 LAMMPS mechanics steps (docs/design.md decision 5).

    dt capped by every fix's max_window (e.g. the thermal update stays monotone)
    checkpoint (x, v, omega, f, torque, fields) at t
    K = 1 with a predictor: theta^{L+1,0} extrapolated from the accepted windows, written to the
        converged fields (coupler/coupling/predictor.py); without: theta^{L+1,0} = theta^L
    for K = 1 .. K_d:
        fixes.before_mechanics   -- stiffness factors from theta^{L+1,K-1} (called at the end
                                    of iteration K-1, so that K can be inferred)
        if they changed (or K = 1): K > 1 restores the checkpoint (exact, by atom tag), then
        LAMMPS: n steps of dt/n  -- positions r^{L+1,K}; else (``exact_repeat yes``, the default)
        pass K would repeat pass K-1 bitwise: LAMMPS still holds its end state, and when every
        fix's field update depends on the positions and the window's start only
        (``repeats_at_same_positions``; no acceleration), iteration K is inferred: it would
        reproduce iteration K-1 bitwise, so w = 0 for every measure, Z_K = 0, accepted at K
        with the paper's Lambda_K (coupling.csv ``inferred`` 1, summary.json
        ``inferred_iterations``); else the fields are updated again at the same positions
        if K >= 6 and the window is caught in an exact 2-cycle (pass K would start as pass K-2
        did: the same inputs and LAMMPS neighbour state, ``_cycle_tail``): iterations K..K_d
        repeat K-2 and K-1 in turn, their w are known, none reaches TOL, so the window is
        rejected at K_d without running them (summary.json ``cycle_inferred_iterations``)
        graph of contacts at r^{L+1,K}
        fixes.after_mechanics    -- current (if inside the iteration), heat -> theta^{L+1,K}
        acceleration of the converged fields (K > 1)
        w per measure (eq 47); Z_K = max over measures w/TOL (eq 48)
        explicit scheme         -> accept after one pass
        Z_K <= 1                -> accept: fixes.accept, coupling.csv, accepted-state output;
                                   dt from eq 49 (coupler/coupling/controller.py); the
                                   predictor records the accepted fields
                                   (K = 1 is tested only with a predictor, on the fields alone)
        Z_K > 1 and K <  K_d    -> next iteration
        Z_K > 1 and K == K_d    -> reject: smaller window, redo from t (``early_reject yes``:
                                   already when Z_K cannot reach 1 by K_d at its rate, controller.py)
    without feedback to the mechanics (no fix feeds it), iteration 2 would repeat iteration 1
    exactly: the window is accepted after one pass. At dt_min, on NaN, or when LAMMPS itself
    fails, the run stops (NumericalFailure) with the last accepted state saved.

The parts: measures (coupler/coupling/measures.py), the predictor (coupler/coupling/predictor.py),
the acceleration (coupler/coupling/acceleration.py), the window controller
(coupler/coupling/controller.py). The
host (coupler/stagger.py) provides the engine, the fixes and what happens on acceptance.
"""
from __future__ import annotations

import math
import time

import numpy as np
from mpi4py import MPI

from coupler import api
from coupler.arrays import same
from coupler.coupling.measures import FieldMeasure, WindowRows, ratio
from coupler.errors import LammpsError, NumericalFailure
from coupler.graph import by_tag


class WindowLoop:
    """Algorithm 1 for one window, composing measures, acceleration and controller.

    Parameters
    ----------
    host : Stagger
        The coupled run: ``engine``, ``fixes``, ``settings``, ``acceleration``, ``predictor``, ``context()``,
        ``hook()``, ``accept_window()``, ``fail()``, ``dump_checkpoint()`` and the counters.
    """

    def __init__(self, host):
        self.host = host

    def converged_fields(self) -> list[api.Converged]:
        """The fields the fixes declare converged and the engine holds, in fix order.

        Returns
        -------
        list of coupler.api.Converged
            One error measure each (eq 47).
        """
        eng = self.host.engine
        out = []
        for fx in self.host.fixes:
            out += [c for c in fx.converge if c.field in eng.fields and c not in out]
        return out

    def _by_tag(self, name: str) -> np.ndarray:
        eng = self.host.engine
        return by_tag(eng.comm, eng.tags(), eng.atoms(name))

    def _predicting(self, fields) -> bool:
        """Whether this run's windows start from predicted fields: a predictor is chosen, and
        the converged fields feed the mechanics (else one pass is accepted anyway)."""
        host = self.host
        return host.predictor.active and host.mechanics_fed and bool(fields)

    def accepted_fields(self, fields=None) -> dict:
        """The converged fields of the current state, tag-indexed (the predictor's points).

        Parameters
        ----------
        fields : list of coupler.api.Converged, optional
            Default: :meth:`converged_fields`.

        Returns
        -------
        dict of str to ndarray
            Field name -> values by atom tag (the same on every rank).
        """
        fields = self.converged_fields() if fields is None else fields
        return {c.field: self._by_tag("d_" + c.field) for c in fields}

    def begin_run(self) -> None:
        """A coupled run starts: the predictor continues from the accepted state (or starts over
        from it when a script command changed the fields; coupler/coupling/predictor.py)."""
        host = self.host
        pending = getattr(host, "pending_predictor", None)
        if pending is not None:   # a resumed run: the checkpoint's history
            host.predictor.load_state(pending)
            host.pending_predictor = None
        fields = self.converged_fields()
        if self._predicting(fields):
            host.predictor.begin(host.engine.time, self.accepted_fields(fields))

    def record_accepted(self) -> None:
        """The predictor's newest point: the converged fields of the state just accepted, after
        the fixes' accept (their values as written out) and before a checkpoint saves them."""
        fields = self.converged_fields()
        if self._predicting(fields):
            self.host.predictor.record(self.host.engine.time, self.accepted_fields(fields))

    def window(self, window: float, mech_dt_cap: float, controller) -> float:
        """Advance one accepted window (redoing it smaller as needed); returns its length (s).

        Parameters
        ----------
        window : float
            The window to try (s).
        mech_dt_cap : float
            The mechanics step (s): the script's timestep (kept; only a window shorter than one
            step runs a shorter one).
        controller : WindowController
            Eq 49 and the bounds.

        Returns
        -------
        float
        """
        host = self.host
        eng, s = host.engine, host.settings
        cap_ctx = host.context(window, 0)
        cap = min((fx.max_window(cap_ctx) for fx in host.fixes if fx.has(api.MAX_WINDOW)), default=math.inf)
        del cap_ctx   # it holds the accepted state's graph, which the window's iterates replace
        window = controller.capped(window, cap)
        fields = self.converged_fields()
        predicting = self._predicting(fields)
        while True:
            # whole steps of the script's timestep, ending at the next output step at the latest
            nsub, window, h = controller.steps(window, mech_dt_cap, host.steps_to_output())
            host.window_start_time = eng.time
            t0 = time.perf_counter()
            cp = eng.checkpoint()
            host.add_time("checkpoint", time.perf_counter() - t0)
            # this rank's rows: the atoms it owns at the checkpoint; u^L is the checkpoint's
            rows = WindowRows(host.comm, cp.tags)
            # u^L is the checkpoint's own arrays (nothing writes into a checkpoint or a measure's start)
            measures = [FieldMeasure("r", None, s.tolerance("r"), cp.arrays["x"])]
            measures += [FieldMeasure(c.name, c.field, s.tolerance(c.name), cp.arrays["d_" + c.field])
                         for c in fields]
            outcome, lam = None, 1.0
            errors = {m.name: 0.0 for m in measures}
            violations = {}   # Z_K by K (eq 48)
            mech_inputs = None
            passes = inferred = 0   # LAMMPS passes run, iterations inferred (this attempt)
            ahead = None   # iteration K+1's context and mechanics inputs, prepared at the end of K
            # iterations of this attempt by K, for the 2-cycle inference (_cycle_tail): their
            # mechanics inputs, neighbour-state fingerprint after the pass, iterates and w
            history = {} if self._cycles_inferable() else None
            natoms = eng.natoms
            for k in range(1, s.iterations + 1):
                if ahead is None:
                    ctx = host.context(window, k)
                    if k == 1 and predicting:
                        guess = host.predictor.predict(eng.time, window)
                        if guess is not None:   # theta^{L+1,0}: what the mechanics will read
                            self._write_fields(measures[1:], [guess[m.field] for m in measures[1:]])
                            for m in measures[1:]:
                                m.prev = guess[m.field][rows.tags]   # (tag-indexed: the rows' values)
                    host.hook(api.BEFORE_MECHANICS, ctx)
                    inputs_now = self._mechanics_inputs()
                else:
                    ctx, inputs_now = ahead
                    ahead = None
                # nothing the mechanics reads changed since pass K-1: a re-run would reproduce
                # its end state bitwise, and LAMMPS still holds it (exact_repeat)
                repeat = k > 1 and s.exact_repeat and self._same_everywhere(inputs_now, mech_inputs)
                if repeat and self._inferable():
                    # ... and every field update is a function of the positions and the window's
                    # start: iteration K would reproduce iteration K-1 bitwise, so its measures are
                    # w = 0 exactly (Z_K = 0) and Lambda_K is the one such w give: accepted at K
                    # as the paper's algorithm accepts it, with the state of iteration K-1
                    host.iterations += 1
                    host.inferred_iterations += 1
                    inferred += 1
                    errors = {name: 0.0 for name in errors}
                    lam = controller.factor(measures, errors, k)
                    outcome = "accept"
                    break
                if not repeat and history is not None and k >= 4 and eng.natoms == natoms:
                    tail = self._cycle_tail(k, inputs_now, history, measures, rows, controller, window,
                                            violations)
                    if tail is not None:
                        # iterations K..k_end provably repeat iterations K-2 and K-1 in turn, none
                        # reaches TOL: rejected at k_end as the paper's loop rejects it, with the
                        # iterate of k_end as LAMMPS's state (it holds iteration K-1's, the same)
                        k_end, errors, lam = tail
                        skipped = k_end - k + 1
                        k = k_end
                        host.iterations += skipped
                        host.inferred_iterations += skipped
                        host.cycle_iterations += skipped
                        outcome = "reject"
                        break
                if not repeat:
                    if k > 1:   # back to t; the fields keep their latest iterate
                        t0 = time.perf_counter()
                        eng.restore(cp, fields=False)
                        host.add_time("checkpoint", time.perf_counter() - t0)
                    self._mechanics(cp, window, nsub, h)
                    passes += 1
                    # (from pass 3 on: a 2-cycle shows from iteration 6, and most windows end at 2)
                    fingerprint = eng.neighbor_state() if history is not None and k >= 3 else None
                mech_inputs = inputs_now
                graph = None   # the previous iterate's graph is released before the new one is read
                graph = ctx.build_graph()
                host.absorb_new_atoms(ctx)   # a fix pour or deposit of this pass (fields not acting on it)
                host.hook(api.AFTER_MECHANICS, ctx)
                host.iterations += 1
                # the iterates on this rank's rows (atoms that changed rank in the pass exchanged)
                aligned = rows.align(eng.tags(), rank=eng.tag_rank())
                iterates = aligned.collect([eng.atoms("x")] + [eng.field(m.field) for m in measures[1:]])
                if k > 1 and len(measures) > 1 and host.acceleration.active:
                    iterates[1:] = self._accelerate(measures[1:], iterates[1:], rows, aligned)
                # eq 47: per-rank parts of the two sums of every measure and whether this rank's
                # iterate is finite, one reduction (the ranks' non-finite count stops the window)
                finite = self._finite_here(measures)
                parts = [part for m, now in zip(measures, iterates) for part in m.sums(now)] if finite \
                    else [0.0] * (2 * len(measures))
                totals = rows.sums(parts + [0.0 if finite else 1.0])
                if totals[-1] > 0.0:
                    outcome = "nan"
                    break
                errors = {m.name: ratio(totals[2 * n], totals[2 * n + 1]) for n, m in enumerate(measures)}
                if k == 1:
                    for m in measures:
                        m.first = errors[m.name]
                if history is not None:
                    # the iterates themselves: nothing writes into them (each pass collects new ones)
                    history[k] = (inputs_now, fingerprint, list(iterates), errors)
                    history.pop(k - 3, None)   # the 2-cycle test looks back three iterations
                if not s.implicit:
                    outcome, lam = "accept", 1.0
                    break
                if k > 1 or not host.mechanics_fed or predicting:
                    if k == 1 and not predicting:
                        # no feedback to the mechanics: iteration 2 would reproduce iteration 1 exactly
                        errors = {name: 0.0 for name in errors}
                    elif k == 1:
                        # predicted: r^{L+1,1} answers the predicted fields exactly; the fixed
                        # point's residual is the fields' against their prediction
                        errors["r"] = 0.0
                    z = max(errors[m.name] / m.tol for m in measures)
                    lam = controller.factor(measures, errors, k)
                    if z <= 1.0:
                        outcome = "accept"
                        break
                    violations[k] = z
                    if (controller.hopeless(z, violations.get(k - 2) if k - 2 >= 2 else None, k)
                            and not controller.at_floor(window)):   # at dt_min a rejection fails the run
                        break   # early_reject: it cannot reach TOL by K_d at this rate
                for m, now in zip(measures, iterates):
                    m.advance(now)
                if k < s.iterations:   # iteration K+1's mechanics inputs, from the iterate just made
                    ctx_next = host.context(window, k + 1)
                    host.hook(api.BEFORE_MECHANICS, ctx_next)
                    ahead = (ctx_next, self._mechanics_inputs())
            if outcome is None:
                outcome = "reject"
            if outcome == "accept":
                host.replay_window(cp, window, nsub, h)   # LAMMPS's time-dependent fixes, if any
                # the window's start state and iterates are done with: released before the
                # fixes' accept (their solves hold a run's memory peak; the checkpoint is 164 B
                # per atom)
                cp = measures = iterates = aligned = history = mech_inputs = inputs_now = None
                host.acceleration.accept()
                host.accept_window(window, nsub, k, errors, passes=passes, inferred=inferred)
                host.dt = controller.after_accept(host.dt, lam)
                return window
            # rejected: back to t, smaller window
            host.rejections += 1
            host.acceleration.reject()
            t0 = time.perf_counter()
            eng.restore(cp)
            host.add_time("checkpoint", time.perf_counter() - t0)
            host.hook(api.REJECT, host.context(window, 0))
            if controller.at_floor(window):
                host.fail(outcome, errors, window, cp)
            window = controller.after_reject(window, lam, outcome)
            host.dt = window

    def _cycles_inferable(self) -> bool:
        """Whether this run's windows may infer the tail of an exact 2-cycle (``_cycle_tail``):
        ``exact_repeat``, Algorithm 1's iteration (implicit), iterations inferable as for a repeat
        (``_inferable``), and a neighbour-state fingerprint from the plugin."""
        s = self.host.settings
        return s.exact_repeat and s.implicit and self.host.engine.has_neighbor_state and self._inferable()

    def _cycle_tail(self, k: int, inputs_now, history: dict, measures, rows, controller, window,
                    violations: dict):
        """The rest of a window caught in an exact 2-cycle, without running it, or None.

        Pass K starts from the checkpoint as pass K-2 did, with the same mechanics inputs, and
        LAMMPS's neighbour state after pass K-1 (fingerprint: list, build positions, atom order,
        schedule) is that after pass K-3, which pass K-2 started from. A pass is a deterministic
        function of these (its dynamic start state is the restored checkpoint), so pass K repeats
        pass K-2 bitwise, pass K+1 pass K-1, and so on; every fix's field update depends on the
        positions and the window's start only (``_inferable``), so iterate K equals iterate K-2,
        K+1 equals K-1, ... Then w_K is iterate K-2 measured against iterate K-1 (computed here
        from the kept iterates) and w_J = w_{J-2} for J > K. The loop's own tests are replayed on
        these w (Z_J <= 1 accepts, ``early_reject``'s rate test, K_d rejects): when it would reject
        at k_end with LAMMPS holding the end state of a pass that equals pass K-1 (k_end - K odd),
        the window is settled without a pass: the paper's rejection, the same w, Lambda and final
        state. If it would accept (the state there is not held) or the parity differs (pass K is
        run, and the test repeats at K+1), None.

        Returns
        -------
        (int, dict, float) or None
            k_end, w by measure at k_end, Lambda_{k_end}.
        """
        if not all(j in history for j in (k - 1, k - 2, k - 3)):
            return None
        comm = self.host.comm
        same_state = history[k - 1][1] is not None and history[k - 1][1] == history[k - 3][1]
        if comm.Get_size() > 1:
            same_state = bool(comm.allreduce(same_state, op=MPI.LAND))
        if not same_state or not self._same_everywhere(inputs_now, history[k - 2][0]):
            return None
        # w_K: iterate K (= K-2) against iterate K-1 (the measures' prev), one reduction
        totals = rows.sums([part for m, old in zip(measures, history[k - 2][2]) for part in m.sums(old)])
        at_k = {m.name: ratio(totals[2 * n], totals[2 * n + 1]) for n, m in enumerate(measures)}
        before = history[k - 1][3]
        seen = dict(violations)
        for j in range(k, self.host.settings.iterations + 1):
            errors = at_k if (j - k) % 2 == 0 else before
            z = max(errors[m.name] / m.tol for m in measures)
            lam = controller.factor(measures, errors, j)
            if z <= 1.0:
                return None   # it would accept at j: that iterate's state is not held
            seen[j] = z
            if (controller.hopeless(z, seen.get(j - 2) if j - 2 >= 2 else None, j)
                    and not controller.at_floor(window)):
                break
        if (j - k) % 2 == 0:
            return None   # the end state is pass K's: run it, and the test holds again at K+1
        violations.update(seen)
        return j, errors, lam

    def _mechanics(self, cp, window: float, nsub: int, h: float) -> None:
        """n LAMMPS steps of h: positions r^{L+1,K}."""
        host = self.host
        eng = host.engine
        t0 = time.perf_counter()
        if eng.dt != h:
            eng.command(f"timestep {h!r}")
        try:
            eng.run(nsub, pre=host.need_pre, bounds=host.run_bounds(nsub))
        except LammpsError as err:   # the mechanics itself failed: not bad input
            # LAMMPS may have lost atoms, so its state cannot be restored: the checkpoint (the
            # last accepted state) is written out as a dump instead
            host.dump_checkpoint(cp, "last_good.lammpstrj")
            raise NumericalFailure(
                f"at t = {host.window_start_time:.6g} s LAMMPS stopped inside a coupling window "
                f"of {window:.3g} s ({nsub} steps): {err.lammps_message}; the last accepted "
                f"state is saved in last_good.lammpstrj") from None
        host.need_pre = False
        host.lammps_steps += nsub
        host.lammps_passes += 1
        host.add_time("lammps", time.perf_counter() - t0)

    def _accelerate(self, measures, proposed: list[np.ndarray], rows, aligned) -> list[np.ndarray]:
        """The acceleration's next iterate of the converged fields (this rank's rows), written
        back to the fields of the atoms as LAMMPS holds them now."""
        eng = self.host.engine
        sizes = [len(p) for p in proposed]
        previous = np.concatenate([m.prev for m in measures])
        merged = self.host.acceleration.next(previous, np.concatenate(proposed), rows.space(len(measures)))
        out = np.split(merged, np.cumsum(sizes)[:-1])
        for m, values in zip(measures, aligned.scatter(out)):
            eng.field(m.field)[...] = values
        return out

    def _write_fields(self, measures, arrays) -> None:
        """Tag-indexed global values (the predictor's) into the measures' per-atom fields."""
        eng = self.host.engine
        tags = eng.tags()
        for m, values in zip(measures, arrays):
            eng.field(m.field)[...] = values[tags]

    def _mechanics_inputs(self) -> list:
        """What the mechanics reads from the fixes that feed it (after their before_mechanics)."""
        return [fx.mechanics_inputs() for fx in self.host.fixes if fx.feeds_mechanics]

    def _inferable(self) -> bool:
        """Whether an iteration whose pass would repeat the previous one can be inferred: every
        fix's field update repeats at the same positions (``repeats_at_same_positions``) and no
        acceleration keeps state from the iterates (it would store one more column)."""
        host = self.host
        return not host.acceleration.active and all(fx.repeats_at_same_positions(host.settings)
                                                    for fx in host.fixes if fx.has(api.AFTER_MECHANICS))

    def _same_everywhere(self, a, b) -> bool:
        comm = self.host.comm
        equal = b is not None and same(a, b)
        return bool(comm.allreduce(equal, op=MPI.LAND)) if comm.Get_size() > 1 else equal

    def _finite_here(self, measures) -> bool:
        """Whether this rank's positions and measured fields are finite (not collective: the
        window loop reduces it with the error sums of eq 47)."""
        eng = self.host.engine
        ok = bool(np.isfinite(eng.atoms("x")).all())
        for m in measures[1:]:
            ok &= bool(np.isfinite(eng.field(m.field)).all())
        return ok
