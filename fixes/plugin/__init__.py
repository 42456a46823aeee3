"""Build and load helper for the project's LAMMPS plugin (docs/design.md decision 4).

The plugin provides ``pair_style granular/soften`` and ``fix wall/gran/soften``: LAMMPS's
granular no-history contact law with each contact's elastic stiffness scaled by per-atom
stiffness factors s_i in (0, 1] (per-atom double property ``d_stiffness`` by default).

``ensure_built()`` compiles the C++ sources of this folder with the mpich wheel's
``mpicxx`` against the headers the LAMMPS wheel ships (``<lammps pkg>/include/lammps``)
into a cache folder keyed by a hash of the sources, so a rebuild happens only when a
source, the compiler flags or the LAMMPS wheel change. Typical use::

    from fixes.plugin import ensure_built, load_command
    lmp.command(load_command(ensure_built(comm)))
"""
from __future__ import annotations

import os
import pathlib
import shutil
import subprocess
import sys
import sysconfig
import tempfile

__all__ = [
    "PAIR_STYLES",
    "PRECONDITIONERS",
    "FIX_STYLES",
    "BondForces",
    "PluginBuildError",
    "ensure_built",
    "load_command",
    "source_files",
]

PAIR_STYLES = ("granular/soften",)
# the compiled CG's preconditioners, in the numbering of sinter_precond.h's Kind
PRECONDITIONERS = ("jacobi", "ic0", "mic0", "dic", "mdic")
FIX_STYLES = ("wall/gran/soften",)

SOURCE_DIR = pathlib.Path(__file__).resolve().parent
LIBRARY_NAME = "sinter_granular_soften.so"
CXXFLAGS = ("-std=c++17", "-O2", "-fPIC", "-shared", "-DLAMMPS_SMALLBIG")
CACHE_ENV = "SINTER_PLUGIN_CACHE"


class PluginBuildError(RuntimeError):
    """The plugin could not be compiled; the message is one line naming the cause."""


def source_files() -> list[pathlib.Path]:
    """The plugin's C++ sources and headers, sorted (the hash depends on the order).

    Returns
    -------
    list of pathlib.Path
        The .cpp and .h files of fixes/plugin.
    """
    return sorted(p for p in SOURCE_DIR.iterdir() if p.suffix in (".cpp", ".h"))


def _lammps_include_dir() -> pathlib.Path:
    # the wheel's CMake config points one directory too high (docs/design.md sec. 3): ask Python
    try:
        import lammps  # noqa: F401  (only its location is needed)
    except ImportError as exc:  # libmpi not preloaded, or lammps missing
        raise PluginBuildError(f"cannot import the lammps package to find its headers: {exc}") from None
    include = pathlib.Path(lammps.__file__).resolve().parent / "include" / "lammps"
    if not (include / "pair.h").is_file():
        raise PluginBuildError(f"LAMMPS headers not found: {include}/pair.h is missing")
    return include


def _find_compiler() -> pathlib.Path:
    candidates = [
        pathlib.Path(sysconfig.get_path("scripts")) / "mpicxx",
        pathlib.Path(sys.prefix) / "bin" / "mpicxx",
    ]
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    found = shutil.which("mpicxx")
    if found:
        return pathlib.Path(found)
    raise PluginBuildError(
        f"mpicxx not found in {candidates[0].parent} nor on PATH (install the mpich wheel: pip install mpich)"
    )


def _source_hash(compiler: pathlib.Path, include: pathlib.Path) -> str:
    import hashlib   # here: it loads OpenSSL's libcrypto (3.5 MiB resident), which a run that
    #                  does not build or load the plugin (plain LAMMPS under sinter run) never needs

    digest = hashlib.sha256()
    for path in source_files():
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(" ".join(CXXFLAGS).encode())
    digest.update(str(compiler).encode())
    # a different LAMMPS wheel means a different ABI
    digest.update((include / "pair.h").read_bytes())
    digest.update((include / "fix.h").read_bytes())
    return digest.hexdigest()[:16]


def _cache_root() -> pathlib.Path:
    override = os.environ.get(CACHE_ENV)
    if override:
        return pathlib.Path(override).expanduser()
    return pathlib.Path.home() / ".cache" / "lammps-sinter"


def _first_error_line(output: str) -> str:
    lines = [line.strip() for line in output.splitlines() if line.strip()]
    for line in lines:
        if "error" in line.lower():
            return line
    return lines[0] if lines else "no compiler output"


def _build() -> pathlib.Path:
    compiler = _find_compiler()
    include = _lammps_include_dir()
    target_dir = _cache_root() / f"plugin-{_source_hash(compiler, include)}"
    target = target_dir / LIBRARY_NAME
    if target.is_file():
        return target
    target_dir.mkdir(parents=True, exist_ok=True)
    # compile to a temporary name in the same folder, then rename: concurrent builders
    # (several test processes) never see a half-written library
    fd, tmp_name = tempfile.mkstemp(prefix=".build-", suffix=".so", dir=target_dir)
    os.close(fd)
    command = [str(compiler), *CXXFLAGS, f"-I{include}", "-o", tmp_name,
               *(str(p) for p in source_files() if p.suffix == ".cpp")]
    try:
        result = subprocess.run(command, capture_output=True, text=True)
    except OSError as exc:
        os.unlink(tmp_name)
        raise PluginBuildError(f"cannot run {compiler}: {exc}") from None
    if result.returncode != 0:
        os.unlink(tmp_name)
        raise PluginBuildError(f"plugin compilation failed: {_first_error_line(result.stderr + result.stdout)}")
    os.replace(tmp_name, target)
    return target


def ensure_built(comm=None) -> pathlib.Path:
    """Compile the plugin if needed and return the path of the shared library.

    comm: an mpi4py communicator, or None for a serial caller. Under MPI rank 0 builds
    and broadcasts the path (or the error message); every rank raises the same
    PluginBuildError if the build failed.

    Parameters
    ----------
    comm : mpi4py.MPI.Comm, optional
        The communicator of the ranks that will load the plugin; None: a serial caller.

    Returns
    -------
    pathlib.Path
        The shared library (in the build cache keyed by the sources' hash).
    """
    if comm is None or comm.Get_size() == 1:
        return _build()
    outcome: tuple[str, str]
    if comm.Get_rank() == 0:
        try:
            outcome = ("ok", str(_build()))
        except PluginBuildError as exc:
            outcome = ("error", str(exc))
    else:
        outcome = ("", "")
    status, value = comm.bcast(outcome if comm.Get_rank() == 0 else None, root=0)
    if status != "ok":
        raise PluginBuildError(value)
    return pathlib.Path(value)


def load_command(path: os.PathLike | str) -> str:
    """The LAMMPS command that loads the plugin library at ``path``.

    Parameters
    ----------
    path : path-like
        The shared library (from :func:`ensure_built`).

    Returns
    -------
    str
        ``plugin load PATH``.
    """
    return f"plugin load {pathlib.Path(path)}"


class BondForces:
    """The C++ half of ``fix sinter/bond``: a ``fix ID all SINTER/BONDS`` computing the bond
    forces (eq 18-19) in LAMMPS's force loop (fixes/plugin/fix_sinter_bonds.cpp), fed with the
    bond list through the plugin's C entry points (ctypes, on every rank: collective).

    engine: the coupler's Engine (its LAMMPS has the plugin loaded); fix_id: the LAMMPS fix ID;
    stiffness K_b (N/m^2), exponent p_b, rupture strain (inf: never), factor: the per-atom
    stiffness factor property name (None: K_b constant).

    Parameters
    ----------
    engine : coupler.engine.Engine
        The LAMMPS gate; its LAMMPS has the plugin loaded.
    fix_id : str
        The LAMMPS fix ID of the SINTER/BONDS fix this creates.
    stiffness : float
        K_b (N/m^2).
    exponent : float
        p_b (dimensionless).
    rupture : float
        The rupture strain (dimensionless); inf: bonds never break.
    factor : str or None
        The per-atom stiffness factor property (e.g. ``d_stiffness``); None: K_b constant.
    """

    def __init__(self, engine, fix_id: str, stiffness: float, exponent: float, rupture: float,
                 factor: str | None):
        import ctypes

        rupture_text = "inf" if rupture == float("inf") else repr(float(rupture))
        engine.command(f"fix {fix_id} all SINTER/BONDS {float(stiffness)!r} {float(exponent)!r} "
                       f"{rupture_text} {factor or 'NULL'}")
        self._id = fix_id.encode()
        self._handle = engine.lammps_handle
        library = ctypes.CDLL(str(ensure_built(engine.comm)), mode=ctypes.RTLD_GLOBAL)
        self._set = library.sinter_bonds_set
        self._set.restype = ctypes.c_int
        self._set.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_long] + [ctypes.c_void_p] * 4
        self._broken = library.sinter_bonds_broken
        self._broken.restype = ctypes.c_long
        self._broken.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_void_p]
        self._control = library.sinter_bonds_control
        self._control.restype = ctypes.c_long
        self._control.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int]
        self._count = 0

    def set(self, tag_i, tag_j, area, radius_sum) -> None:
        """Replace the bond list (tags int64, neck areas m^2, R_i + R_j m); clears ruptures.

        Parameters
        ----------
        tag_i, tag_j : array_like of int
            The atom IDs of each bond's ends.
        area : array_like of float
            The neck area A_ij at formation (m^2).
        radius_sum : array_like of float
            R_i + R_j at formation (m).
        """
        import numpy as np

        arrays = [np.ascontiguousarray(tag_i, dtype=np.int64), np.ascontiguousarray(tag_j, dtype=np.int64),
                  np.ascontiguousarray(area, dtype=float), np.ascontiguousarray(radius_sum, dtype=float)]
        self._count = len(arrays[0])
        if self._set(self._handle, self._id, self._count, *(a.ctypes.data for a in arrays)) != 0:
            raise RuntimeError("the plugin's SINTER/BONDS fix is missing")
        self._keep = arrays   # the C++ side copied them; kept only to outlive the call

    def broken(self):
        """This rank's rupture flags of the current list.

        Returns
        -------
        ndarray of bool
            One per bond of the last :meth:`set`, True where this rank saw it rupture.
        """
        import numpy as np

        out = np.zeros(self._count, dtype=np.uint8)
        self._broken(self._handle, self._id, out.ctypes.data)
        return out.astype(bool)

    def forget_at_next_force(self) -> None:
        self._control(self._handle, self._id, 0)

    def forget_now(self) -> None:
        self._control(self._handle, self._id, 1)

    def lost_partners(self) -> int:
        """Bonds seen with one end on this rank and the other nowhere since the last call.

        Returns
        -------
        int
            Their count (the plugin resets it).
        """
        return int(self._control(self._handle, self._id, 2))
