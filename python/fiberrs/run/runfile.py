"""Run files: one crash-safe HDF5 file per run, laid out after H5MD 1.1, and XDMF sidecars.

Layout (lengths in ``L`` and times in ``T`` for a Case; the scene's own units otherwise)::

    /h5md                       attrs version = [1, 1]; author (name), creator (name, version)
    /particles/fiber/box        attrs dimension = 3, boundary = ["none", "none", "none"]; in a
                                periodic cell boundary = ["periodic"] * 3 and the dataset
                                edges (3, 3), the lattice vectors L_1, L_2, L_3 as rows (the
                                positions stay unwrapped; the case TOML's [cell] rebuilds it)
    /particles/fiber/position/value   (n_frames, N_F, 3) float64, chunked along time, gzip
    /particles/fiber/position/time    (n_frames,) float64
    /particles/fiber/position/step    (n_frames,) int64 (frame index)
    /particles/fiber/radius     (N_F,) bead radii
    /particles/fiber/species    (N_F,) index of the fiber each bead belongs to
    /particles/obstacle/box
    /particles/obstacle/position (N_O, 3), /particles/obstacle/radius (N_O,)
    /parameters                 attrs fiber_offsets, fiber_radius, v_perp, cutoff_factor, units
    /parameters/case_toml       the full case file (TOML text; enough to rebuild the run)
    /parameters/frame_times     (n_planned,) every frame time the run will produce
    /parameters/provenance      attrs fiberrs/numpy/scipy/h5py/HDF5/Python versions, git hash
                                of the build (:func:`build_commit`), start time, command line,
                                resume times
    /parameters/run             attrs status ("running", "completed", "interrupted", "failed"),
                                message, summary_json, finished_at, obstacle_mode_json
    /parameters/run summary_json  :func:`fiberrs.analysis.summary` as JSON: one object for a
                                one-fiber run, a list of one object per fiber (each with its
                                ``fiber`` index) for several; "" when there is none. Files of
                                fiberrs before per-fiber analysis hold one object also for
                                several fibers, computed as if they were one fiber: reading
                                ignores it (:attr:`RunFile.summary` is ``None``).
    /parameters/run obstacle_mode_json  the obstacle solver of the run as JSON
                                (``System.obstacle_mode``: solver, constraint_rings, n_near,
                                n_jacobian, preconditioner_blocks, CG counters), written when
                                the run starts and updated when it closes (the last segment's
                                counters); absent in files of fiberrs before it
    /parameters/solver_stats    attrs n_steps, n_rhs, n_jacobian, n_lu, wall_time (all segments)
    /parameters/noise_word_pos  (n_frames,) uint64, a stochastic run only (kT > 0, SPEC §13):
                                the word position of the noise stream (ChaCha12 of the case's
                                seed) at each frame, written before the frame's time; --resume
                                continues the stream from the last one, bit for bit

Crash safety: frames are written in HDF5 SWMR mode (single writer, multiple readers) and flushed
one by one, so the file is consistent at every instant. A clean end (completed, interrupted or
failed) closes the file normally, readable everywhere; for other tools, run ``h5clear -s FILE``
once on a file whose writer was killed (``SIGKILL``).

Reading: every reader (:func:`read_run`, :func:`load`, the command line, ``--resume``, the sweep
store) validates the file first (:mod:`fiberrs.run.validate`): a damaged file is a
:class:`~fiberrs.errors.RunFileError` naming the file and each damaged dataset, and
``recover=True`` reads its intact frames. A file left open by a killed or running writer is read
through a read-only view that presents it as closed (HDF5's SWMR reading would retry a missing
part of a file cut short for minutes).
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import logging
import math
import os
import platform
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any
from xml.sax.saxutils import escape

import numpy as np
import scipy
from numpy.typing import NDArray

from .. import _core
from .._version import package_version
from ..casefile.config import CaseFile, parse_case_toml
from ..model.errors import Damage
from .simulation import Result, Simulation, SolverStats
from .validate import POSITION, open_hdf5, read_fields

if TYPE_CHECKING:
    import h5py
else:  # imported on first use (fiberrs._dependencies)
    from .._dependencies import h5py

log = logging.getLogger("fiberrs")

__all__ = [
    "RunFile",
    "RunWriter",
    "build_commit",
    "compact",
    "load",
    "open_run",
    "provenance",
    "read_run",
    "start_run_file",
    "write_xdmf",
]

FloatArray = NDArray[np.float64]
#: The dataset of the noise stream's word position per frame, in ``/parameters`` (kT > 0).
NOISE_WORD_POS = "noise_word_pos"
#: Frames per HDF5 chunk along time in a finished file. While a run is being written each frame
#: is its own chunk (SWMR rewrites of a partial chunk would leave the old copies as dead space);
#: a cleanly closed file is compacted into chunks of this many frames.
CHUNK_FRAMES = 64
_COMPRESSION: dict[str, Any] = {"compression": "gzip", "compression_opts": 4, "shuffle": True}


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


#: :func:`build_commit` of an extension that does not record its commit.
UNRECORDED_COMMIT = "unknown (not recorded at build time)"


def build_commit() -> str:
    """The git commit the compiled extension was built from, as recorded at build time
    (``fiberrs._core.build_info()``): the hash, with ``-dirty`` when tracked files differed
    from it. Never read from a git checkout at run time: that would name whatever checkout
    happens to surround the installed package. ``unknown (...)`` says why it is not known."""
    info = getattr(_core, "build_info", None)
    if info is None:
        return UNRECORDED_COMMIT
    data = dict(info())
    commit = str(data.get("commit") or "unknown")
    if commit == "unknown":
        return "unknown (built outside a git checkout)"
    return commit + ("-dirty" if data.get("dirty") else "")


def provenance() -> dict[str, str]:
    """Versions, the build's git commit (:func:`build_commit`), start time and command line."""
    return {
        "fiberrs_version": package_version(),
        "git_hash": build_commit(),
        "python_version": platform.python_version(),
        "numpy_version": np.__version__,
        "scipy_version": scipy.__version__,
        "h5py_version": h5py.__version__,
        "hdf5_version": h5py.version.hdf5_version,
        "platform": platform.platform(),
        "start_time": _now(),
        "command": " ".join(sys.argv),
    }


# ----------------------------------------------------------------------------------------------
# Reading
# ----------------------------------------------------------------------------------------------


@contextlib.contextmanager
def open_run(path: str | Path) -> Iterator[h5py.File]:
    """Open a run file for reading as an ``h5py.File``, also when its writer was killed or is
    still running (:func:`fiberrs.run.validate.open_hdf5`; its contents are not checked: read
    them with :func:`read_run`)."""
    with open_hdf5(path) as (fh, _damage):
        yield fh


@dataclass
class RunFile:
    """Everything stored in a run file (arrays in memory). ``n_frames`` complete frames.

    A file read with ``recover=True`` (:func:`read_run`) that is damaged holds its intact frames
    only, ``status = "damaged"``, ``damage`` the problems found (each a
    :class:`~fiberrs.errors.Damage`), ``message`` what was recovered; ``recorded_status`` is the
    status the file records and ``n_stored`` the frame times it stores.
    """

    path: Path
    case_toml: str
    times: FloatArray
    positions: FloatArray
    frame_times: FloatArray
    obstacle_positions: FloatArray
    obstacle_radii: FloatArray
    fiber_radii: FloatArray
    fiber_offsets: list[int]
    fiber_radius: float
    v_perp: float
    cutoff_factor: float
    status: str
    message: str
    stats: dict[str, float] = field(default_factory=dict)
    summary: dict[str, Any] | list[dict[str, Any]] | None = None
    provenance: dict[str, str] = field(default_factory=dict)
    obstacle_mode: dict[str, Any] | None = None
    damage: list[Damage] = field(default_factory=list)
    recorded_status: str = ""
    n_stored: int = 0
    #: The noise stream's word position at each frame (a stochastic run), else ``None``.
    noise_word_pos: NDArray[np.uint64] | None = None

    @property
    def n_frames(self) -> int:
        """Number of complete frames."""
        return int(self.times.shape[0])

    @property
    def n_fibers(self) -> int:
        """Number of fibers."""
        return len(self.fiber_offsets) - 1

    @property
    def fiber_summaries(self) -> list[dict[str, Any]] | None:
        """The stored analysis summary as one dict per fiber (each with its ``fiber`` index),
        for one fiber too; ``None`` when the file holds none."""
        if self.summary is None:
            return None
        if isinstance(self.summary, dict):
            return [{"fiber": 0, **self.summary}]
        return list(self.summary)

    @property
    def config(self) -> CaseFile:
        """The case file the run was made from."""
        return parse_case_toml(self.case_toml, f"{self.path}:/parameters/case_toml")


def read_run(path: str | Path, *, recover: bool = False) -> RunFile:
    """Read a run file, including a partial one (killed, interrupted or failed), validated
    (:func:`fiberrs.run.validate.read_fields`).

    ``recover=True`` reads the intact frames of a damaged file (``status = "damaged"``,
    ``damage`` the problems) instead of raising.

    Raises
    ------
    RunFileError
        the file is damaged (each damaged dataset named), or nothing can be recovered from it.
    FileNotFoundError
        ``path`` does not exist.
    """
    fields = read_fields(path, recover=recover)
    text = fields.pop("summary_text")
    offsets = fields["fiber_offsets"]
    fields["summary"] = _stored_summary(fields["path"], text, len(offsets) - 1)
    return RunFile(**fields)


def _stored_summary(
    path: Path, text: str | None, n_fibers: int
) -> dict[str, Any] | list[dict[str, Any]] | None:
    """The ``summary_json`` of a run file; ``None`` when there is none, or when an older fiberrs
    stored one summary for a run with several fibers (it treated them as one fiber)."""
    if not text:
        return None
    value = json.loads(text)
    if n_fibers > 1 and isinstance(value, dict):
        log.warning(
            "%s: ignoring its analysis summary, written by a fiberrs that analysed %d fibers "
            "as one; recompute it with fiberrs.analysis.summary(fiberrs.load(path))",
            path,
            n_fibers,
        )
        return None
    return value


def load(path: str | Path, *, recover: bool = False) -> Result:
    """Read a run file back as a :class:`~fiberrs.Result` (the one ``Simulation.run`` returns),
    for a partial or killed run too. A run killed before it could close has ``status="running"``
    and a message saying so. Lengths in ``L``, times in ``T`` for a Case.

    The file is validated first (:func:`read_run`): a damaged one raises a
    :class:`~fiberrs.errors.RunFileError` naming the file and each damaged dataset, unless
    ``recover=True``, which returns its intact frames (the frames before the first damaged one)
    with ``status="damaged"`` and a message saying what was recovered.
    """
    rf = read_run(path, recover=recover)
    cfg = rf.config
    case = cfg.to_scene(check_geometry=False) if cfg.is_scene else cfg.to_case()
    message = rf.message
    if rf.status == "running" and not message:
        message = (
            "the run did not close its file (killed, or still running); continue it with "
            "`fiberrs run CASE.toml -o FILE --resume`"
        )
    keys = SolverStats.__dataclass_fields__
    kept: dict[str, Any] = {k: v for k, v in rf.stats.items() if k in keys}
    stats = SolverStats(**kept)
    return Result(
        times=rf.times,
        positions=rf.positions,
        obstacle_positions=rf.obstacle_positions,
        obstacle_radii=rf.obstacle_radii,
        fiber_radius=rf.fiber_radius,
        fiber_radii=rf.fiber_radii,
        fiber_offsets=rf.fiber_offsets,
        v_perp=rf.v_perp,
        cutoff_factor=rf.cutoff_factor,
        case=case,
        stats=stats,
        status=rf.status,
        message=message,
        obstacle_mode=rf.obstacle_mode,
    )


# ----------------------------------------------------------------------------------------------
# Writing
# ----------------------------------------------------------------------------------------------


class RunWriter:
    """Appends frames to a new run file as they are produced (SWMR, flushed per frame).

    ``path`` must not exist unless ``replace=True`` (the header is written to a temporary file
    and moved into place). ``previous`` holds frames of an earlier segment (resume) that are
    copied first. Use :meth:`append` as ``Simulation.run``'s ``on_frame`` and :meth:`close` at
    the end.
    """

    def __init__(
        self,
        path: str | Path,
        config: CaseFile,
        sim: Simulation,
        *,
        previous: RunFile | None = None,
        replace: bool = False,
    ) -> None:
        self.path = Path(path)
        if self.path.exists() and not replace:
            raise FileExistsError(f"{self.path} exists")
        self.n_frames = 0
        n_f = int(sim.system.n_fiber_beads)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        prov = dict(previous.provenance) if previous is not None else provenance()
        if previous is not None:
            stamps = [s for s in prov.get("resumed_at", "").split(",") if s]
            prov["resumed_at"] = ",".join([*stamps, _now()])
        self._stats0 = dict(previous.stats) if previous is not None else {}
        self._system = sim.system
        self._file: h5py.File | None = None
        try:
            with h5py.File(tmp, "w", libver="latest") as f:
                self._header(f, config, sim, n_f, prov)
                if previous is not None and previous.n_frames:
                    pos = f[POSITION]
                    k = previous.n_frames
                    for name in ("value", "time", "step"):
                        pos[name].resize(k, axis=0)
                    pos["value"][:] = previous.positions
                    pos["time"][:] = previous.times
                    pos["step"][:] = np.arange(k)
                    if previous.noise_word_pos is not None and NOISE_WORD_POS in f["parameters"]:
                        f["parameters"][NOISE_WORD_POS].resize(k, axis=0)
                        f["parameters"][NOISE_WORD_POS][:] = previous.noise_word_pos[:k]
                    self.n_frames = k
            # Switch to SWMR mode *before* the file takes its final name: a file opened for
            # plain writing is unreadable if the process is killed, one in SWMR mode is not.
            fh = h5py.File(tmp, "a", libver="latest")
            try:
                fh.swmr_mode = True
                os.replace(tmp, self.path)
            except BaseException:
                fh.close()
                raise
            self._file = fh
        finally:
            if tmp.exists():
                tmp.unlink()
        pos = self._file[POSITION]
        self._value, self._time, self._step = pos["value"], pos["time"], pos["step"]
        self._noise = self._file["parameters"].get(NOISE_WORD_POS)

    @staticmethod
    def _header(
        f: Any, config: CaseFile, sim: Simulation | None, n_f: int, prov: dict[str, Any]
    ) -> None:
        """Write the header of a run file; ``sim=None`` (the file as it is before the set-up,
        :func:`start_run_file`): no fiber bead, no obstacle, ``NaN`` scales."""
        str_dt = h5py.string_dtype()
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.array([1, 1], dtype=np.int32)
        h5md.create_group("author").attrs["name"] = os.environ.get("USER", "unknown")
        creator = h5md.create_group("creator")
        creator.attrs["name"] = "fiberrs"
        creator.attrs["version"] = package_version()
        cell = None if sim is None else getattr(sim.scene, "cell", None)
        for group in ("particles/fiber", "particles/obstacle"):
            box = f.create_group(f"{group}/box")
            box.attrs["dimension"] = np.int32(3)
            if cell is None:
                box.attrs["boundary"] = np.array([b"none"] * 3, dtype="S8")
            else:  # H5MD: a periodic box, its edge vectors as the rows of `edges`
                box.attrs["boundary"] = np.array([b"periodic"] * 3, dtype="S8")
                box["edges"] = np.asarray(cell.vectors, dtype=float)
        pos = f.create_group(POSITION)
        pos.create_dataset(
            "value",
            shape=(0, n_f, 3),
            maxshape=(None, n_f if n_f else None, 3),  # n_f = 0: a file before its set-up
            dtype="f8",
            chunks=(1, max(n_f, 1), 3),
            **_COMPRESSION,
        )
        pos["value"].attrs["unit"] = "L" if not config.is_scene else "length"
        pos.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(256,))
        pos["time"].attrs["unit"] = "T" if not config.is_scene else "time"
        pos.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(256,))
        if sim is None:
            radii, offsets = np.zeros(0), [0]
            obstacles, obstacle_radii = np.zeros((0, 3)), np.zeros(0)
            fiber_radius = v_perp = cutoff = math.nan
            obstacle_mode = ""
        else:
            radii = np.asarray(sim.system.fiber_radii, dtype=float)
            offsets = [int(x) for x in sim.system.fiber_offsets]
            obstacles = np.asarray(sim.obstacle_positions, dtype=float).reshape(-1, 3)
            obstacle_radii = np.asarray(sim.obstacle_radii, dtype=float).reshape(-1)
            fiber_radius = float(sim.scene.fibers[0].radius)
            v_perp, cutoff = float(sim.v_perp), float(sim.scene.cutoff_factor)
            obstacle_mode = json.dumps(dict(sim.system.obstacle_mode))
        f["particles/fiber/radius"] = radii
        species = np.zeros(n_f, dtype=np.int32)
        for i, (lo, hi) in enumerate(zip(offsets[:-1], offsets[1:], strict=True)):
            species[lo:hi] = i
        f["particles/fiber/species"] = species
        f["particles/obstacle/position"] = obstacles
        f["particles/obstacle/radius"] = obstacle_radii
        params = f.create_group("parameters")
        params.attrs["fiber_offsets"] = np.asarray(offsets, dtype=np.int64)
        params.attrs["fiber_radius"] = fiber_radius
        params.attrs["v_perp"] = v_perp
        params.attrs["cutoff_factor"] = cutoff
        params.attrs["units"] = "scene units" if config.is_scene else "L, T = L eta / W, F^G"
        params.create_dataset("case_toml", data=config.to_toml(comments=False), dtype=str_dt)
        params["frame_times"] = config.run.frame_times()
        pv = params.create_group("provenance")
        for k, v in prov.items():
            pv.attrs[k] = str(v)
        run = params.create_group("run")
        run.attrs["status"] = "running"
        run.attrs["message"] = ""
        run.attrs["summary_json"] = ""
        run.attrs["finished_at"] = ""
        run.attrs["obstacle_mode_json"] = obstacle_mode
        if sim is not None and sim.case.kT > 0:
            params.create_dataset(
                NOISE_WORD_POS, shape=(0,), maxshape=(None,), dtype="u8", chunks=(256,)
            )
        st = params.create_group("solver_stats")
        for k in ("n_steps", "n_rhs", "n_jacobian", "n_lu", "wall_time"):
            st.attrs[k] = 0

    def append(
        self, k: int, t: float, positions: FloatArray, noise_word_pos: int | None = None
    ) -> None:
        """Append one frame (``on_frame`` signature; ``k`` is ignored) and flush it; a
        stochastic run's frame also records ``noise_word_pos``, the noise stream's state."""
        if self._file is None:
            raise RuntimeError("the run file is closed")
        n = self.n_frames
        self._value.resize(n + 1, axis=0)
        self._value[n] = positions
        self._value.flush()
        self._step.resize(n + 1, axis=0)
        self._step[n] = n
        self._step.flush()
        if self._noise is not None:
            if noise_word_pos is None:
                raise ValueError("noise_word_pos: required for a frame of a stochastic run")
            self._noise.resize(n + 1, axis=0)
            self._noise[n] = noise_word_pos
            self._noise.flush()
        self._time.resize(n + 1, axis=0)  # the time is written last: it marks the frame complete
        self._time[n] = t
        self._time.flush()
        self.n_frames = n + 1

    def close(
        self,
        status: str,
        message: str = "",
        stats: dict[str, float] | None = None,
        summary: dict[str, Any] | list[dict[str, Any]] | None = None,
    ) -> None:
        """Leave SWMR mode and record the final status, statistics (added to those of earlier
        segments), analysis summary (:func:`fiberrs.analysis.summary`: a dict, or a list of
        one per fiber) and the obstacle solver's mode with its counters (this segment's)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        run = {
            "status": status,
            "message": message,
            "finished_at": _now(),
            "summary_json": json.dumps(summary) if summary is not None else "",
            "obstacle_mode_json": json.dumps(dict(self._system.obstacle_mode)),
        }
        totals = {k: type(v)(self._stats0.get(k, 0)) + v for k, v in (stats or {}).items()}
        overrides: dict[str, dict[str, Any]] = {
            "parameters/run": run,
            "parameters/solver_stats": totals,
        }
        try:
            # The final file is written under a temporary name and moved into place, so a
            # SIGKILL at any moment leaves either the complete file or the SWMR one before it.
            compact(self.path, attrs=overrides)
        except (OSError, KeyError) as exc:
            log.warning("could not compact %s (%s); recording the status in place", self.path, exc)
            with h5py.File(self.path, "a", libver="latest") as f:
                for group, values in overrides.items():
                    for k, v in values.items():
                        f[group].attrs[k] = v

    def abandon(self) -> None:
        """Close the file without a final status (it stays ``"running"``)."""
        if self._file is not None:
            self._file.close()
            self._file = None


def start_run_file(path: str | Path, config: CaseFile) -> None:
    """Create the run file of ``config`` before the run's set-up (the equilibrium shape, the
    obstacle factorization), so that a run killed at any moment leaves a file that
    ``fiberrs run CASE -o FILE --resume`` continues: the header of the case (its TOML, the
    frame times, the provenance, ``status = "running"``) with no frame, no fiber bead and no
    obstacle yet. Written under a temporary name and moved into place (it replaces ``path``);
    :class:`RunWriter` replaces it the same way once the set-up is done."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp")
    try:
        with h5py.File(tmp, "w", libver="latest") as f:
            RunWriter._header(f, config, None, 0, provenance())
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()


def compact(path: str | Path, attrs: dict[str, dict[str, Any]] | None = None) -> None:
    """Rewrite a closed run file with the positions in chunks of :data:`CHUNK_FRAMES` frames
    (written to a temporary file, then moved into place). ``attrs`` maps group names to
    attributes set in the new file (how :meth:`RunWriter.close` records the final status)."""
    p = Path(path)
    tmp = p.with_name(f".{p.name}.{os.getpid()}.compact")
    try:
        with h5py.File(p, "r") as src, h5py.File(tmp, "w", libver="latest") as dst:

            def copy(name: str, obj: Any) -> None:
                if name == f"{POSITION}/value":
                    return  # last, below
                if isinstance(obj, h5py.Group):
                    group = dst.require_group(name)
                    group.attrs.update(obj.attrs)
                    group.attrs.update((attrs or {}).get(name, {}))
                else:
                    src.copy(obj, dst, name=name)

            src.visititems(copy)
            # The frames last: a copy of the file cut short keeps its header (the case, the
            # radii, the obstacle) and the frames before the cut (fiberrs.load(recover=True)).
            value = src[f"{POSITION}/value"]
            data = value[...]
            n, n_f = data.shape[0], data.shape[1]
            d = dst.create_dataset(
                f"{POSITION}/value",
                data=data,
                maxshape=(None, n_f, 3),
                chunks=(max(1, min(CHUNK_FRAMES, n)), n_f, 3),
                **_COMPRESSION,
            )
            d.attrs.update(value.attrs)
        with open(tmp, "rb+") as fh:  # on disk before it replaces the original
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()


# ----------------------------------------------------------------------------------------------
# XDMF sidecar for ParaView / VisIt
# ----------------------------------------------------------------------------------------------


def write_xdmf(path: str | Path, output: str | Path | None = None) -> Path:
    """Write an XDMF 3 sidecar (``FILE.xdmf`` next to ``FILE.h5`` by default) that points into
    the run file: a temporal collection of the fiber beads (polylines when all fibers have the
    same number of beads, with ``radius`` and ``fiber`` point data) and the static obstacle
    beads (``radius``). Open the ``.xdmf`` in ParaView ("Xdmf3 Reader"), e.g. with a Glyph
    filter (sphere, scale by ``radius``, factor 2) for beads to scale."""
    src = Path(path)
    out = Path(output) if output is not None else src.with_suffix(".xdmf")
    rf = read_run(src)
    try:
        rel = os.path.relpath(src.resolve(), out.resolve().parent)
    except ValueError:  # different drives on Windows
        rel = str(src.resolve())
    h5 = escape(rel)
    n, n_f = rf.n_frames, int(rf.positions.shape[1])
    n_o = rf.obstacle_radii.shape[0]
    offs = rf.fiber_offsets
    sizes = [hi - lo for lo, hi in zip(offs[:-1], offs[1:], strict=True)]

    def item(dims: str, dataset: str, kind: str = "Float", precision: int = 8) -> str:
        return (
            f'<DataItem Dimensions="{dims}" NumberType="{kind}" Precision="{precision}" '
            f'Format="HDF">{h5}:{dataset}</DataItem>'
        )

    if len(set(sizes)) == 1:
        conn = " ".join(str(i) for i in range(n_f))
        topo = (
            f'<Topology TopologyType="Polyline" NumberOfElements="{len(sizes)}" '
            f'NodesPerElement="{sizes[0]}"><DataItem Dimensions="{len(sizes)} {sizes[0]}" '
            f'NumberType="Int" Format="XML">{conn}</DataItem></Topology>'
        )
    else:
        topo = f'<Topology TopologyType="Polyvertex" NumberOfElements="{n_f}"/>'
    fiber_attrs = (
        f'<Attribute Name="radius" AttributeType="Scalar" Center="Node">'
        f"{item(str(n_f), '/particles/fiber/radius')}</Attribute>"
        f'<Attribute Name="fiber" AttributeType="Scalar" Center="Node">'
        f"{item(str(n_f), '/particles/fiber/species', 'Int', 4)}</Attribute>"
    )
    lines = [
        '<?xml version="1.0" ?>',
        '<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>',
        '<Xdmf Version="3.0" xmlns:xi="http://www.w3.org/2001/XInclude">',
        "<Domain>",
    ]
    if n_o:
        lines += [
            '<Grid Name="obstacle" GridType="Uniform">',
            f'<Topology TopologyType="Polyvertex" NumberOfElements="{n_o}"/>',
            f'<Geometry GeometryType="XYZ">{item(f"{n_o} 3", "/particles/obstacle/position")}'
            "</Geometry>",
            '<Attribute Name="radius" AttributeType="Scalar" Center="Node">'
            f"{item(str(n_o), '/particles/obstacle/radius')}</Attribute>",
            "</Grid>",
        ]
    lines.append('<Grid Name="fiber" GridType="Collection" CollectionType="Temporal">')
    for k in range(n):
        lines += [
            f'<Grid Name="frame {k}" GridType="Uniform">',
            f'<Time Value="{float(rf.times[k])!r}"/>',
            topo,
            '<Geometry GeometryType="XYZ">'
            f'<DataItem ItemType="HyperSlab" Dimensions="1 {n_f} 3" Type="HyperSlab">'
            f'<DataItem Dimensions="3 3" Format="XML">{k} 0 0 1 1 1 1 {n_f} 3</DataItem>'
            f"{item(f'{n} {n_f} 3', f'/{POSITION}/value')}"
            "</DataItem></Geometry>",
            fiber_attrs,
            "</Grid>",
        ]
    lines += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    out.write_text("\n".join(lines), encoding="utf-8")
    return out
