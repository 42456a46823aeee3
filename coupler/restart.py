"""Checkpoints of a coupled run: LAMMPS's restart file and the coupler's state, as one pair.

A checkpoint ``NAME`` is two files: LAMMPS's own restart file ``NAME`` (atoms, per-atom fields,
box, groups, pair coefficients) and the coupler's state ``NAME.sinter`` (the stagger's window
size and counters, every sinter fix's state, the forces of the last mechanics step, where the
script was). The state is data, never code (docs/design.md decision 9): a NumPy ``.npz`` archive
(read with ``allow_pickle=False``) holding the arrays and one JSON document (``__meta__``) with
everything else, stamped with a format name and version that are checked on read.

The pair is bound by a generation: the state records a fresh generation id and the SHA-256 of
the restart file written with it. Each file is written under a temporary name and renamed, so
neither is ever half-written; a run killed between the two renames leaves a restart file of
one generation beside a state of another, and reading such a pair is refused with a message
(a resumed run either continues exactly or does not start).

Every function here is collective (all ranks call it); rank 0 reads and writes the files and
shares the outcome, so an unwritable folder is a clean error on every rank, not a hang.
"""
from __future__ import annotations

import json
import os
import uuid
import zipfile
from dataclasses import dataclass, field

import numpy as np

# the checkpoint of `sinter run --checkpoint DT`
DEFAULT_CHECKPOINT = "checkpoint.restart"
FORMAT_NAME = "lammps-sinter coupler state"
FORMAT_VERSION = 1
STATE_SUFFIX = ".sinter"
META_KEY = "__meta__"
# the stagger's own scalars a resumed run continues with
STAGGER_KEYS = ("dt", "coupling_steps", "iterations", "rejections", "lammps_steps", "current_ready",
                "started", "next_checkpoint", "lammps_passes", "inferred_iterations", "coupled_steps_accepted",
                "cycle_iterations")
#: counters added later: a checkpoint written before them resumes them from 0
STAGGER_KEYS_OPTIONAL = ("lammps_passes", "inferred_iterations", "coupled_steps_accepted", "cycle_iterations")


class CheckpointError(Exception):
    """A checkpoint cannot be written or read; ``str(err)`` is the one-line reason."""


@dataclass
class CheckpointState:
    """A checkpoint's coupler state as read back: ``meta`` (the JSON document) and the
    arrays it refers to (``arrays[name]``).

    Parameters
    ----------
    meta : dict
        The JSON document (step, time, natoms, stagger and fix states, position).
    arrays : dict of str to ndarray
        The arrays the document refers to by name.
    """

    meta: dict
    arrays: dict = field(default_factory=dict)

    @property
    def fixes(self) -> dict:
        """Each sinter fix's state() by fix ID, arrays put back in place."""
        return {fix_id: _decode(value, self.arrays) for fix_id, value in self.meta["fixes"].items()}

    @property
    def predictor(self) -> dict | None:
        """The predictor's history (Predictor.state()), arrays put back; None if not saved."""
        value = self.meta.get("predictor")
        return None if value is None else _decode(value, self.arrays)


def state_path(path: str) -> str:
    """The coupler-state file that belongs to the restart file ``path``.

    Parameters
    ----------
    path : str
        A LAMMPS restart file.

    Returns
    -------
    str
        ``path`` + ``.sinter``.
    """
    return f"{path}{STATE_SUFFIX}"


# ---- writing -------------------------------------------------------------------------------
def write_checkpoint(stagger, path: str, position: dict | None = None) -> None:
    """Write the pair ``path`` + ``path.sinter`` (collective). ``position`` says where in the
    script the run is (for ``sinter run --resume``). Afterwards LAMMPS is set up again with the
    forces of the last step kept, exactly as a run resumed from this pair starts.

    Parameters
    ----------
    stagger : coupler.stagger.Stagger
        The coupled run (its engine, communicator, fixes and loop state).
    path : str
        The restart file; the coupler state goes to ``path.sinter``.
    position : dict, optional
        Where in the script the run is (Interpreter.script_position).
    """
    eng, comm = stagger.engine, stagger.comm
    rank0 = comm.Get_rank() == 0
    tmp_restart, tmp_state = f"{path}.tmp", state_path(path) + ".tmp"
    generation = comm.bcast(uuid.uuid4().hex if rank0 else None, root=0)
    _collective(comm, lambda: _probe_writable(tmp_state))
    # LAMMPS's time is atime + (step - atimestep) dt, and every `timestep` command folds the
    # elapsed time into atime: a resumed run, whose script sets the timestep again, would round
    # differently. Anchor the time at this step (atimestep = step) in both runs.
    eng.anchor_time()
    before = eng.checkpoint()
    from coupler.engine import LammpsError

    try:
        eng.command(f"write_restart {tmp_restart}")
    except LammpsError as err:
        _collective(comm, lambda: _remove(tmp_restart, tmp_state))
        raise CheckpointError(f"cannot write the checkpoint {path}: {err.lammps_message}") from None
    # write_restart migrates atoms and rebuilds ghosts: LAMMPS's neighbour lists are stale now
    if (position or {}).get("in_run"):
        # inside a run: LAMMPS's set-up now, with the forces of velocity Verlet's last half step
        # put back, as the resumed run starts; the window-size cap reads the last contact graph:
        # take it from the new neighbour lists too (their order changes the cap's round-off)
        eng.setup_keeping(before, ("f", "torque"))
        stagger.need_pre = False
        stagger.rebuild_graph()
    # between runs the next run's set-up does it, in both runs (one set-up each: a second one
    # would not be idempotent for every contact model with history)
    forces = _gather_by_tag(comm, before)
    meta = {"format": FORMAT_NAME, "version": FORMAT_VERSION, "generation": generation,
            "step": eng.step, "time": eng.time, "natoms": eng.natoms, "ranks": comm.Get_size(),
            "script": str(stagger.runner.script), "variables": stagger.runner.variables,
            "position": position or {}, "phases": stagger.runner.summary.get("phases", []),
            "stagger": {key: getattr(stagger, key) for key in STAGGER_KEYS}}
    for fx in stagger.fixes:   # state kept rank by rank, brought together (collective)
        fx.share_state(comm)

    def finish():   # rank 0
        arrays = dict(forces)
        meta["fixes"] = {fx.id: _encode(fx.state(), arrays, f"fix.{fx.id}") for fx in stagger.fixes}
        # the predictor's history of accepted fields (coupler/coupling/predictor.py)
        meta["predictor"] = _encode(stagger.predictor.state(), arrays, "predictor")
        meta["restart_sha256"] = _sha256(tmp_restart)
        _write_state(tmp_state, meta, arrays)
        os.replace(tmp_restart, path)
        os.replace(tmp_state, state_path(path))

    try:
        _collective(comm, finish)
    finally:
        if rank0:
            _remove(tmp_restart, tmp_state)


def _write_state(path: str, meta: dict, arrays: dict) -> None:
    document = json.dumps(meta, allow_nan=True).encode()
    with open(path, "wb") as handle:
        np.savez(handle, **{META_KEY: np.frombuffer(document, dtype=np.uint8)}, **arrays)


def _probe_writable(path: str) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    try:
        with open(path, "wb"):
            pass
    except OSError as err:
        raise CheckpointError(f"cannot write into {folder}: {err.strerror}") from None
    os.unlink(path)


def _remove(*paths) -> None:
    for p in paths:
        try:
            os.unlink(p)
        except OSError:   # absent, or a read-only folder: nothing to clean
            pass


def _collective(comm, action) -> None:
    """Run ``action`` (on rank 0 it does the I/O, elsewhere it is a no-op) and raise the same
    CheckpointError on every rank if it failed there."""
    message = None
    if comm.Get_rank() == 0:
        try:
            action()
        except OSError as err:
            message = f"{err.filename or ''}: {err.strerror or err}".lstrip(": ")
        except CheckpointError as err:
            message = str(err)
    message = comm.bcast(message, root=0) if comm.Get_size() > 1 else message
    if message is not None:
        raise CheckpointError(message if message.startswith("cannot") else f"cannot write the checkpoint: {message}")


def _gather_by_tag(comm, cp) -> dict:
    """The saved forces and torques of every rank, sorted by tag, on rank 0 (else empty)."""
    parts = comm.gather((cp.tags, cp.arrays["f"], cp.arrays["torque"]), root=0)
    if comm.Get_rank() != 0:
        return {}
    tags = np.concatenate([p[0] for p in parts])
    order = np.argsort(tags)
    return {"atoms.tag": tags[order], "atoms.f": np.concatenate([p[1] for p in parts])[order],
            "atoms.torque": np.concatenate([p[2] for p in parts])[order]}


def _sha256(path: str) -> str:
    import hashlib   # here, not at the top: it loads OpenSSL's libcrypto (3.5 MiB resident), which
    #                  a run that writes no restart (plain LAMMPS under sinter run) never needs

    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ---- encoding: JSON for scalars and lists, npz entries for arrays --------------------------------
def _encode(value, arrays: dict, key: str):
    if isinstance(value, np.ndarray):
        arrays[key] = value
        return {"__array__": key}
    if isinstance(value, dict):
        return {str(k): _encode(v, arrays, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_encode(v, arrays, f"{key}.{k}") for k, v in enumerate(value)]
    if isinstance(value, np.generic):
        return value.item()
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"checkpoint state {key}: {type(value).__name__} is not data (array, number, text, list, dict)")


def _decode(value, arrays: dict):
    if isinstance(value, dict):
        if set(value) == {"__array__"}:
            return arrays[value["__array__"]]
        return {k: _decode(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_decode(v, arrays) for v in value]
    return value


# ---- reading -------------------------------------------------------------------------------
def read_checkpoint(path: str, comm) -> CheckpointState | None:
    """The coupler state of the checkpoint ``path`` (collective), checked against the restart
    file ``path`` it belongs to; None if there is no ``path.sinter``. Raises CheckpointError
    for a file that is not a coupler state, from another format version, or of another
    generation than the restart file.

    Parameters
    ----------
    path : str
        The LAMMPS restart file.
    comm : mpi4py.MPI.Comm
        Rank 0 reads, the others receive the result.

    Returns
    -------
    CheckpointState or None
    """
    result = None
    if comm.Get_rank() == 0:
        try:
            result = _read_checked(path)
        except CheckpointError as err:
            result = err
        except Exception as err:   # never leave the other ranks waiting in the broadcast
            result = CheckpointError(f"cannot read the checkpoint {os.path.basename(path)}: {err}")
    result = comm.bcast(result, root=0) if comm.Get_size() > 1 else result
    if isinstance(result, CheckpointError):
        raise result
    return result


def _read_checked(path: str) -> CheckpointState | None:
    """The state of the pair ``path``, checked. A run killed between the two renames of a
    checkpoint leaves the new restart file beside the old state and the new state, complete,
    under its temporary name: that commit is finished here (the hash proves the two belong
    together), so such a pair resumes exactly instead of being refused."""
    spath = state_path(path)
    pending = spath + ".tmp"
    if os.path.exists(pending) and os.path.exists(path):
        try:
            if _load(pending, path).meta["restart_sha256"] == _sha256(path):
                os.replace(pending, spath)
        except CheckpointError:
            pass   # half-written: the previous pair stands (checked below)
    _remove(pending, f"{path}.tmp")   # never valid any more
    if not os.path.exists(spath):
        return None
    state = _load(spath, path)
    if _sha256(path) != state.meta["restart_sha256"]:
        raise CheckpointError(
            f"{os.path.basename(path)} and {os.path.basename(spath)} are not one checkpoint: the restart file is "
            f"not the one written with generation {state.meta['generation'][:12]} of the coupler state (they "
            "were written at different times, or one was replaced); refusing to resume from a mixed pair")
    return state


def _load(spath: str, path: str) -> CheckpointState:
    """Read and check one coupler state file (format, version, completeness)."""
    name = os.path.basename(state_path(path))
    try:
        with np.load(spath, allow_pickle=False) as archive:
            arrays = {key: archive[key] for key in archive.files}
        meta = json.loads(arrays.pop(META_KEY).tobytes().decode())
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as err:
        raise CheckpointError(f"{name} is not a coupler state file (truncated or corrupt: "
                              f"{str(err) or type(err).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        raise CheckpointError(f"{name} is not a coupler state file (no '{FORMAT_NAME}' stamp)")
    if meta.get("version") != FORMAT_VERSION:
        raise CheckpointError(f"{name} has coupler state format version {meta.get('version')}; this "
                              f"lammps-sinter reads version {FORMAT_VERSION} only (resume it with the "
                              "version that wrote it, or start the run again)")
    missing = [k for k in ("generation", "restart_sha256", "step", "time", "stagger", "fixes") if k not in meta]
    if missing:
        raise CheckpointError(f"{name} is not a complete coupler state (missing {', '.join(missing)})")
    if not os.path.exists(path):
        raise CheckpointError(f"{name} has no LAMMPS restart file {os.path.basename(path)} beside it")
    return CheckpointState(meta, arrays)
