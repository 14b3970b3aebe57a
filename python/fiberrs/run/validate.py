"""Reading a run file, validated: one check of its structure shared by every reader.

:func:`read_fields` opens a run file (:func:`open_hdf5`) and checks, against the case recorded
in it (``/parameters/case_toml``), the groups and datasets the layout of
:mod:`fiberrs.run.runfile` needs, their dtypes and shapes (beads per fiber, fibers, frames),
the frames (times finite, increasing and equal to the planned frame times, one per stored
frame; positions finite; every chunk readable) and the status attributes against the frames
present. :func:`fiberrs.load`, :func:`~fiberrs.run.runfile.read_run`, ``fiberrs info``,
``plot``, ``movie``, ``export`` and ``check``, ``fiberrs run --resume`` and the sweep store all
read through it.

What is wrong is a :class:`~fiberrs.errors.Damage` (the dataset, what is wrong with it, the first
frame it spoils). A damaged file is a :class:`~fiberrs.errors.RunFileError` naming the file
and every problem; with ``recover=True`` the intact frames (the frames before the first
damaged one) are returned instead, under the status ``"damaged"``, as long as the header that
gives them a meaning (the case, the shapes, the radii and the obstacle) is sound. A file whose
header is damaged, or that HDF5 cannot open, cannot be recovered: the error says so.

Files left open by their writer (killed, or still running in SWMR mode) and files cut short are
read through :class:`_ReadView`, a read-only view whose superblock says the file is closed and
ends where it ends on disk: HDF5 then reads every intact part and fails at once on a missing
one. (HDF5's own SWMR reading retries a missing piece of metadata for minutes instead.)
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

import numpy as np
from numpy.typing import NDArray

from ..casefile.config import CaseFile, ConfigError, parse_case_toml
from ..model.errors import Damage, RunFileError

if TYPE_CHECKING:
    import h5py
else:  # imported on first use (fiberrs._dependencies)
    from .._dependencies import h5py

__all__ = ["STATUSES", "TIME_TOLERANCE", "open_hdf5", "read_fields"]

FloatArray = NDArray[np.float64]
POSITION = "particles/fiber/position"
#: The statuses a run file records in ``/parameters/run@status``.
STATUSES = ("running", "completed", "interrupted", "failed")
#: Statuses whose writer may have stopped inside a frame: ``value`` and ``step`` are written
#: before ``time`` (which marks the frame complete), so they may hold one frame more.
_STOPPED_INSIDE_A_FRAME = ("running", "failed")
#: A stored frame time equals the planned one to ``TIME_TOLERANCE * max(1, t_end)``.
TIME_TOLERANCE = 1e-12
_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_MASK = 0xFFFFFFFF


# ----------------------------------------------------------------------------------------------
# Opening: the superblock, and a read-only view of a file left open or cut short
# ----------------------------------------------------------------------------------------------


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & _MASK


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle`` of ``data``: the checksum HDF5 stores after its
    version 2 and 3 superblocks (``H5_checksum_lookup3``)."""
    n = len(data)
    a = b = c = (0xDEADBEEF + n + initval) & _MASK
    i = 0

    def word(j: int) -> int:
        return int.from_bytes(data[j : j + 4], "little")

    while n > 12:
        a, b, c = (a + word(i)) & _MASK, (b + word(i + 4)) & _MASK, (c + word(i + 8)) & _MASK
        a = ((a - c) & _MASK) ^ _rot(c, 4)
        c = (c + b) & _MASK
        b = ((b - a) & _MASK) ^ _rot(a, 6)
        a = (a + c) & _MASK
        c = ((c - b) & _MASK) ^ _rot(b, 8)
        b = (b + a) & _MASK
        a = ((a - c) & _MASK) ^ _rot(c, 16)
        c = (c + b) & _MASK
        b = ((b - a) & _MASK) ^ _rot(a, 19)
        a = (a + c) & _MASK
        c = ((c - b) & _MASK) ^ _rot(b, 4)
        b = (b + a) & _MASK
        n -= 12
        i += 12
    if n == 0:
        return c
    tail = data[i:] + bytes(12 - n)
    a = (a + int.from_bytes(tail[0:4], "little")) & _MASK
    b = (b + int.from_bytes(tail[4:8], "little")) & _MASK
    c = (c + int.from_bytes(tail[8:12], "little")) & _MASK
    c = ((c ^ b) - _rot(b, 14)) & _MASK
    a = ((a ^ c) - _rot(c, 11)) & _MASK
    b = ((b ^ a) - _rot(a, 25)) & _MASK
    c = ((c ^ b) - _rot(b, 16)) & _MASK
    a = ((a ^ c) - _rot(c, 4)) & _MASK
    b = ((b ^ a) - _rot(a, 14)) & _MASK
    c = ((c ^ b) - _rot(b, 24)) & _MASK
    return c


#: Bytes of a version 2/3 superblock with 8-byte addresses: signature, versions, sizes, flags
#: (byte 11), base, extension, end-of-file (bytes 28-35) and root addresses, checksum (44-47).
_SUPERBLOCK = 48


def _superblock(head: bytes) -> tuple[int, int] | None:
    """``(consistency flags, recorded end of file)`` of a version 2 or 3 superblock with 8-byte
    addresses at the start of the file (every file fiberrs writes, ``libver="latest"``);
    ``None`` for any other start, an intact or not (HDF5 itself then says what it finds)."""
    if len(head) < _SUPERBLOCK or head[:8] != _SIGNATURE or head[8] not in (2, 3) or head[9] != 8:
        return None
    if struct.unpack("<I", head[44:48])[0] != lookup3(head[:44]):
        return None
    return head[11], struct.unpack("<Q", head[28:36])[0]


class _ReadView(io.RawIOBase):
    """A read-only view of a run file whose superblock says it is closed (consistency flags
    cleared) and ends at its size on disk (the checksum recomputed); every other byte is the
    file's. The file on disk is never written."""

    def __init__(self, path: Path, size: int) -> None:
        super().__init__()
        self._fh = open(path, "rb")  # noqa: SIM115 - closed in close()
        head = bytearray(self._fh.read(_SUPERBLOCK))
        head[11] = 0
        head[28:36] = struct.pack("<Q", size)
        head[44:48] = struct.pack("<I", lookup3(bytes(head[:44])))
        self._head, self._size, self._pos = bytes(head), size, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence]
        self._pos = base + offset
        return self._pos

    def tell(self) -> int:
        return self._pos

    def readinto(self, buffer: Any) -> int:
        view = memoryview(buffer).cast("B")
        self._fh.seek(self._pos)
        data = self._fh.read(len(view))
        if self._pos < _SUPERBLOCK and data:
            k = min(_SUPERBLOCK - self._pos, len(data))
            data = self._head[self._pos : self._pos + k] + data[k:]
        view[: len(data)] = data
        self._pos += len(data)
        return len(data)

    def close(self) -> None:
        self._fh.close()
        super().close()


def _nothing(path: Path, problem: str, damage: list[Damage] | None = None) -> RunFileError:
    """The error of a file nothing can be recovered from."""
    found = [Damage("/", problem), *(damage or [])]
    return RunFileError(
        f"{path}: {problem}: nothing can be recovered from it",
        path=path,
        damage=found,
        n_intact=None,
    )


@contextlib.contextmanager
def open_hdf5(path: str | Path) -> Iterator[tuple[h5py.File, list[Damage]]]:
    """Open a run file for reading: ``(file, damage)``, ``damage`` holding the problem of a file
    cut short (its size below the end of file its superblock records).

    A file left open for writing (a writer killed, or still running) or cut short is read
    through a read-only view that presents it as closed (see the module's note); nothing is
    ever written to the file.

    Raises
    ------
    FileNotFoundError
        ``path`` does not exist.
    RunFileError
        a directory, an empty file, a file that is not HDF5, or one HDF5 cannot open (each
        with ``n_intact = None``: nothing can be recovered).
    """
    p = Path(path)
    if p.is_dir():
        raise _nothing(p, "is a directory, not a run file")
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such file")
    size = p.stat().st_size
    if size == 0:
        raise _nothing(p, "is empty (0 bytes)")
    with open(p, "rb") as fh:
        head = fh.read(_SUPERBLOCK)
    damage: list[Damage] = []
    sb = _superblock(head)
    view: _ReadView | None = None
    if sb is not None and (sb[0] or size < sb[1]):
        if size < sb[1]:
            damage.append(Damage("/", f"the file is cut short: {size} of its {sb[1]} bytes"))
        view = _ReadView(p, size)
    try:
        f = h5py.File(view if view is not None else p, "r")
    except OSError as exc:
        if view is not None:
            view.close()
        if not head.startswith(_SIGNATURE):
            raise _nothing(p, "is not an HDF5 file (no HDF5 signature at its start)") from None
        raise _nothing(p, f"HDF5 cannot open it ({exc})", damage) from None
    try:
        yield f, damage
    finally:
        f.close()
        if view is not None:
            view.close()


# ----------------------------------------------------------------------------------------------
# Checking
# ----------------------------------------------------------------------------------------------


def _attrs(obj: Any) -> dict[str, Any]:
    """The attributes of an HDF5 object as Python values (bytes decoded)."""
    out = {}
    for k, v in obj.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        elif isinstance(v, np.ndarray):
            v = [x.decode() if isinstance(x, bytes) else x for x in v.tolist()]
        elif isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


_KINDS = {"f": "floating-point", "i": "integer", "S": "text"}


def _kind_ok(dtype: np.dtype[Any], kind: str) -> bool:
    if kind == "f":
        return dtype.kind == "f"
    if kind == "i":
        return dtype.kind in "iu"
    return dtype.kind in "SUO" or h5py.check_string_dtype(dtype) is not None


def _bead_counts(cfg: CaseFile) -> list[int] | None:
    """The beads of each fiber of the case file, when the file gives them without building the
    scene (a Case; a scene's ``[[fibers]]`` and ``[suspension]``); ``None`` otherwise."""
    if not cfg.is_scene:
        return [int(cfg.case_parameters()["n_beads"])]
    specs: list[Any] = list(cfg.fibers or [])
    counts = [int(spec.count) for spec in specs]
    if cfg.suspension is not None:
        counts += [int(cfg.suspension.n_beads)] * int(cfg.suspension.n_fibers)
    return counts if all(n > 0 for n in counts) else None


class _Check:
    """The problems of one open run file: :meth:`fatal` raises at once (the header that gives
    the frames their meaning), :meth:`add` records a problem the intact frames survive."""

    def __init__(self, f: h5py.File, path: Path, damage: list[Damage]) -> None:
        self.f, self.path, self.damage = f, path, list(damage)

    def fatal(self, dataset: str, problem: str) -> NoReturn:
        first = Damage(dataset, problem)
        lines = [f"{self.path}: damaged run file: {first}"]
        lines += [f"{self.path}: {d}" for d in self.damage]
        lines.append(
            f"{self.path}: nothing can be recovered: the header that describes the frames "
            "is damaged"
        )
        raise RunFileError(
            "\n".join(lines), path=self.path, damage=[first, *self.damage], n_intact=None
        )

    def add(self, dataset: str, problem: str, frame: int | None = None) -> None:
        self.damage.append(Damage(dataset, problem, frame))

    def dataset(self, name: str, kind: str, ndim: int, *, required: bool = True) -> Any:
        """The dataset ``name`` if it exists with elements of ``kind`` (``"f"`` float, ``"i"``
        integer, ``"S"`` text) and ``ndim`` dimensions; otherwise a fatal problem
        (``required``) or a recorded one (``None``)."""
        where = f"/{name}"
        problem = None
        try:
            obj = self.f.get(name)
        except (OSError, RuntimeError, KeyError) as exc:
            obj, problem = None, f"cannot be read ({exc})"
        if problem is None:
            if obj is None:
                problem = "is missing"
            elif not isinstance(obj, h5py.Dataset):
                problem = "is a group, not a dataset"
            elif not _kind_ok(obj.dtype, kind):
                problem = f"must hold {_KINDS[kind]} values, holds dtype {obj.dtype}"
            elif obj.ndim != ndim:
                problem = f"must have {ndim} dimension(s), has shape {obj.shape}"
        if problem is None:
            return obj
        if required:
            self.fatal(where, problem)
        self.add(where, problem)
        return None

    def read(self, name: str, kind: str, ndim: int, *, required: bool = True) -> Any:
        """The values of :meth:`dataset` ``name`` (``None`` where it is missing and not
        ``required``); an unreadable one is a problem like a missing one."""
        d = self.dataset(name, kind, ndim, required=required)
        if d is None:
            return None
        try:
            return d[()]
        except (OSError, RuntimeError) as exc:
            if required:
                self.fatal(f"/{name}", f"cannot be read ({exc})")
            self.add(f"/{name}", f"cannot be read ({exc})")
            return None

    def group_attrs(self, name: str, *, required: bool) -> dict[str, Any] | None:
        """The attributes of group ``name``, or a (fatal or recorded) problem."""
        try:
            obj = self.f.get(name)
            values = _attrs(obj) if isinstance(obj, h5py.Group) else None
        except (OSError, RuntimeError, KeyError) as exc:
            obj, values = None, None
            problem = f"cannot be read ({exc})"
        else:
            problem = "is missing" if obj is None else "is not a group"
        if values is not None:
            return values
        if required:
            self.fatal(f"/{name}", problem)
        self.add(f"/{name}", problem)
        return None

    def scalar(self, attrs: dict[str, Any], group: str, key: str, *, nan_ok: bool) -> float:
        """A finite float attribute (``NaN`` allowed with ``nan_ok``), or a fatal problem."""
        v = attrs.get(key)
        where = f"/{group}@{key}"
        if v is None:
            self.fatal(where, "is missing")
        try:
            x = float(v)
        except (TypeError, ValueError):
            self.fatal(where, f"must be a number, got {v!r}")
        if not (math.isfinite(x) or (nan_ok and math.isnan(x))):
            self.fatal(where, f"must be finite, got {x}")
        return x


def _readable_prefix(d: Any, n: int) -> tuple[Any, int, str]:
    """``(values, k, why)``: the first ``k`` entries of dataset ``d`` (of ``n``) that HDF5 can
    read, chunk by chunk along the first axis, and why the next one cannot (``""``: all read)."""
    try:
        return d[:n], n, ""
    except (OSError, RuntimeError) as exc:
        first_error = str(exc)
    step = d.chunks[0] if d.chunks else n
    parts, k = [], 0
    while k < n:
        try:
            parts.append(d[k : min(n, k + step)])
        except (OSError, RuntimeError) as exc:
            first_error = str(exc)
            break
        k = min(n, k + step)
    empty = np.zeros((0, *d.shape[1:]), dtype=d.dtype)
    return (np.concatenate(parts) if parts else empty), k, first_error


def read_fields(path: str | Path, *, recover: bool = False) -> dict[str, Any]:
    """Read and validate the run file ``path``: the keyword arguments of
    :class:`~fiberrs.run.runfile.RunFile` (its ``path`` included).

    Parameters
    ----------
    path
        the run file.
    recover
        ``False``: any problem raises. ``True``: a file whose header is intact gives its intact
        frames (those before the first damaged one) with ``status = "damaged"``, ``damage``
        the problems and ``message`` saying what was recovered.

    Raises
    ------
    RunFileError
        the file is damaged (every problem found, each naming its dataset; ``n_intact`` the
        frames ``recover=True`` gives), or nothing can be recovered from it (``n_intact`` is
        ``None``).
    FileNotFoundError
        ``path`` does not exist.
    """
    p = Path(path)
    with open_hdf5(p) as (f, found):
        fields = _check(_Check(f, p, found))
    damage: list[Damage] = fields["damage"]
    if damage and not recover:
        raise RunFileError(
            _damaged_message(p, damage, fields["times"]),
            path=p,
            damage=damage,
            n_intact=int(fields["times"].shape[0]),
        )
    if damage:
        fields["message"] = _damaged_message(p, damage, fields["times"], recovered=True)
    return fields


def _span(times: FloatArray) -> str:
    n = times.shape[0]
    if n == 0:
        return "no frame"
    return f"{n} frame{'s' if n > 1 else ''}, t = {times[0]:g} .. {times[-1]:g}"


def _damaged_message(
    path: Path, damage: list[Damage], times: FloatArray, recovered: bool = False
) -> str:
    """The text of a damaged file's error (or, ``recovered``, of its recovered result)."""
    lines = [f"{path}: damaged run file: {damage[0]}"]
    lines += [f"{path}: {d}" for d in damage[1:]]
    n = times.shape[0]
    if recovered:
        lines.append(f"{path}: recovered the intact frames ({_span(times)})")
    elif n:
        lines.append(
            f"{path}: the intact frames ({_span(times)}) can be recovered: "
            f"`fiberrs check {path}`, fiberrs.load(path, recover=True), or "
            f"`fiberrs run CASE -o {path} --resume` to continue from the last one"
        )
    else:
        lines.append(
            f"{path}: no intact frame; `fiberrs run CASE -o {path} --resume` starts it again"
        )
    return "\n".join(lines)


def _check(c: _Check) -> dict[str, Any]:
    """Every check of :func:`read_fields` on an open file; the fields and ``damage``."""
    f = c.f
    # -- the case: what the frames mean --------------------------------------------------------
    pa = c.group_attrs("parameters", required=True) or {}
    toml = c.read("parameters/case_toml", "S", 0)
    case_toml = toml.decode() if isinstance(toml, bytes) else str(toml)
    try:
        cfg = parse_case_toml(case_toml, f"{c.path}:/parameters/case_toml")
    except ConfigError as exc:
        c.fatal("/parameters/case_toml", f"is not a valid case file ({exc})")
    planned = cfg.run.frame_times()
    n_planned = int(planned.size)
    t_end = float(planned[-1]) if n_planned else 0.0

    # -- the header: fibers, radii, obstacle -------------------------------------------------
    raw = pa.get("fiber_offsets")
    try:
        offsets = [int(x) for x in np.asarray(raw).reshape(-1)] if raw is not None else None
    except (TypeError, ValueError):
        offsets = None
    if offsets is None:
        c.fatal(
            "/parameters@fiber_offsets",
            "is missing" if raw is None else f"must be integers, got {raw!r}",
        )
    before_setup = offsets == [0]  # the header written before the set-up: no bead yet
    if offsets[0] != 0 or any(b <= a for a, b in zip(offsets[:-1], offsets[1:], strict=False)):
        c.fatal("/parameters@fiber_offsets", f"must start at 0 and increase, got {offsets}")
    n_f = offsets[-1]
    counts = _bead_counts(cfg)
    sizes = [b - a for a, b in zip(offsets[:-1], offsets[1:], strict=False)]
    if not before_setup and counts is not None and sizes != counts:
        c.fatal(
            "/parameters@fiber_offsets",
            f"gives fibers of {sizes} beads, but the case has fibers of {counts} beads",
        )
    fiber_radius = c.scalar(pa, "parameters", "fiber_radius", nan_ok=before_setup)
    v_perp = c.scalar(pa, "parameters", "v_perp", nan_ok=before_setup)
    cutoff = c.scalar(pa, "parameters", "cutoff_factor", nan_ok=before_setup)
    radii = np.asarray(c.read("particles/fiber/radius", "f", 1), dtype=float)
    if radii.shape != (n_f,) or not np.all(np.isfinite(radii) & (radii > 0)):
        c.fatal(
            "/particles/fiber/radius",
            f"must hold {n_f} finite radii > 0 (one per fiber bead), got shape {radii.shape}"
            if radii.shape != (n_f,)
            else "must hold finite radii > 0",
        )
    obstacles = np.asarray(c.read("particles/obstacle/position", "f", 2), dtype=float)
    obstacle_radii = np.asarray(c.read("particles/obstacle/radius", "f", 1), dtype=float)
    n_o = obstacle_radii.shape[0]
    if obstacles.shape != (n_o, 3) or not np.all(np.isfinite(obstacles)):
        c.fatal(
            "/particles/obstacle/position",
            f"must hold {n_o} finite points (n_obstacle_beads, 3), got shape {obstacles.shape}",
        )
    if not np.all(np.isfinite(obstacle_radii) & (obstacle_radii > 0)):
        c.fatal("/particles/obstacle/radius", "must hold finite radii > 0")
    value = c.dataset(f"{POSITION}/value", "f", 3)
    if value.shape[1:] != (n_f, 3):
        c.fatal(
            f"/{POSITION}/value",
            f"must have shape (n_frames, {n_f}, 3) (the {n_f} fiber beads of "
            f"/parameters@fiber_offsets), has shape {value.shape}",
        )
    time = c.dataset(f"{POSITION}/time", "f", 1)

    # -- what the frames survive: the rest of the header ---------------------------------------
    species = c.read("particles/fiber/species", "i", 1, required=False)
    if species is not None:
        want = np.repeat(np.arange(len(sizes)), sizes) if sizes else np.zeros(0, int)
        if species.shape != want.shape or not np.array_equal(species, want):
            c.add(
                "/particles/fiber/species",
                "does not give the fiber of each bead of /parameters@fiber_offsets",
            )
    stored_planned = c.read("parameters/frame_times", "f", 1, required=False)
    if stored_planned is not None and (
        stored_planned.shape != planned.shape
        or not np.allclose(stored_planned, planned, rtol=0.0, atol=TIME_TOLERANCE * max(1.0, t_end))
    ):
        c.add("/parameters/frame_times", "differs from the frame times of the case's [run] table")
    if "h5md" not in f:
        c.add("/h5md", "is missing")
    _check_box(c, cfg)
    run = c.group_attrs("parameters/run", required=False) or {}
    status = run.get("status")
    if status is None:
        c.add("/parameters/run@status", "is missing")
        status = ""
    elif status not in STATUSES:
        c.add("/parameters/run@status", f"must be one of {', '.join(STATUSES)}, got {status!r}")
    message = str(run.get("message", ""))
    summary_json = _json(c, run, "summary_json")
    obstacle_mode = _json(c, run, "obstacle_mode_json")
    provenance = c.group_attrs("parameters/provenance", required=False) or {}
    stats = c.group_attrs("parameters/solver_stats", required=False) or {}
    bad_stats = [k for k, v in stats.items() if not isinstance(v, (int, float))]
    if bad_stats:
        c.add("/parameters/solver_stats", f"attributes {bad_stats} are not numbers")
        stats = {k: v for k, v in stats.items() if k not in bad_stats}

    # -- the frames ------------------------------------------------------------------------------
    times, positions = _frames(c, value, time, status, planned, t_end)
    n = int(times.shape[0])
    if before_setup and n:
        c.fatal(f"/{POSITION}/value", "holds frames, but the file has no fiber bead")
    if status == "completed" and n < n_planned:
        c.add(
            "/parameters/run@status",
            f'says "completed", but {n} of the {n_planned} planned frames are intact',
        )
    # a stochastic run's noise stream state per frame (SPEC §13; absent otherwise)
    noise_word_pos = None
    if "parameters/noise_word_pos" in f:
        noise = c.read("parameters/noise_word_pos", "i", 1, required=False)
        if noise is not None:
            noise_word_pos = np.asarray(noise[:n], dtype=np.uint64)
    damaged = bool(c.damage)
    return {
        "path": c.path,
        "case_toml": case_toml,
        "times": times,
        "positions": positions,
        "frame_times": planned,
        "obstacle_positions": obstacles,
        "obstacle_radii": obstacle_radii,
        "fiber_radii": radii,
        "fiber_offsets": offsets,
        "fiber_radius": fiber_radius,
        "v_perp": v_perp,
        "cutoff_factor": cutoff,
        "status": "damaged" if damaged else status,
        "message": message,
        "stats": stats,
        "summary_text": summary_json,
        "provenance": {k: str(v) for k, v in provenance.items()},
        "obstacle_mode": json.loads(obstacle_mode) if obstacle_mode else None,
        "damage": c.damage,
        "recorded_status": status,
        "n_stored": int(time.shape[0]),
        "noise_word_pos": noise_word_pos,
    }


def _json(c: _Check, run: dict[str, Any], key: str) -> str:
    """The JSON text of attribute ``key`` of ``/parameters/run`` (``""``: none or unreadable)."""
    text = run.get(key) or ""
    if not isinstance(text, str):
        c.add(f"/parameters/run@{key}", f"must be JSON text, got {type(text).__name__}")
        return ""
    if text:
        try:
            json.loads(text)
        except ValueError as exc:
            c.add(f"/parameters/run@{key}", f"is not valid JSON ({exc})")
            return ""
    return text


def _check_box(c: _Check, cfg: CaseFile) -> None:
    """The H5MD box of the fibers: ``boundary`` none in free space; periodic in a cell, with
    the lattice vectors of the case's ``[cell]`` as ``edges`` (3, 3)."""
    box = c.group_attrs("particles/fiber/box", required=False)
    if box is None:
        return
    boundary = [str(b) for b in box.get("boundary", [])]
    if cfg.cell is None:
        if boundary != ["none"] * 3:
            c.add(
                "/particles/fiber/box@boundary",
                f'must be ["none"] * 3 in free space, got {boundary}',
            )
        return
    if boundary != ["periodic"] * 3:
        c.add(
            "/particles/fiber/box@boundary", f'must be ["periodic"] * 3 in a cell, got {boundary}'
        )
    edges = c.read("particles/fiber/box/edges", "f", 2, required=False)
    if edges is not None:
        vectors = np.asarray(cfg.cell.build().vectors, dtype=float)
        if edges.shape != (3, 3) or not np.allclose(edges, vectors, rtol=1e-12, atol=0.0):
            c.add(
                "/particles/fiber/box/edges", "differ from the lattice vectors of the case's [cell]"
            )


def _frames(
    c: _Check, value: Any, time: Any, status: str, planned: FloatArray, t_end: float
) -> tuple[FloatArray, FloatArray]:
    """The intact frames ``(times, positions)``: readable, one time per frame, times finite,
    increasing and at the planned frame times, positions finite, ``step`` the frame index."""
    n_v, n_t = int(value.shape[0]), int(time.shape[0])
    step = c.dataset(f"{POSITION}/step", "i", 1, required=False)
    n_s = int(step.shape[0]) if step is not None else None
    vname, tname, sname = (f"/{POSITION}/{x}" for x in ("value", "time", "step"))
    inside = status in _STOPPED_INSIDE_A_FRAME
    if n_t > n_v:
        c.add(tname, f"has {n_t} entries but {vname} holds {n_v} frames (one time per frame)", n_v)
    elif n_v > n_t + (1 if inside else 0):
        c.add(vname, f"holds {n_v} frames but {tname} has {n_t} entries (one time per frame)", n_t)
    if n_s is not None and not (n_t <= n_s <= max(n_v, n_t) and n_s <= n_t + (1 if inside else 0)):
        c.add(sname, f"has {n_s} entries but {tname} has {n_t} (one per frame)")
    if n_t > planned.size:
        c.add(
            tname,
            f"has {n_t} entries, more than the {planned.size} frames the case plans",
            int(planned.size),
        )
    n = min(n_t, n_v, planned.size)
    times, k_t, why_t = _readable_prefix(time, n)
    if k_t < n:
        c.add(tname, f"entries from {k_t} cannot be read ({why_t})", k_t)
    positions, k_v, why_v = _readable_prefix(value, min(n, k_t))
    if k_v < min(n, k_t):
        c.add(vname, f"frames from {k_v} cannot be read ({why_v})", k_v)
    n = k_v
    times = np.asarray(times[:n], dtype=float)
    positions = np.asarray(positions[:n], dtype=float)
    checks: list[tuple[str, str, NDArray[np.bool_]]] = [
        (tname, "is not finite", ~np.isfinite(times)),
        (tname, "is not after the time before it", np.r_[False, ~(np.diff(times) > 0)]),
        (
            tname,
            "differs from the planned frame time (/parameters/case_toml [run])",
            np.abs(times - planned[:n]) > TIME_TOLERANCE * max(1.0, t_end),
        ),
        (vname, "is not finite (NaN or inf)", ~np.isfinite(positions).all(axis=(1, 2))),
    ]
    if step is not None and n_s is not None:
        m = min(n, n_s)
        steps, k_s, why_s = _readable_prefix(step, m)
        if k_s < m:  # the frame index only: the frames survive it
            c.add(sname, f"entries from {k_s} cannot be read ({why_s})")
        wrong = np.zeros(n, dtype=bool)
        wrong[:k_s] = np.asarray(steps[:k_s]) != np.arange(k_s)
        checks.append((sname, "is not the frame index", wrong))
    first = n
    what: tuple[str, str] | None = None
    for name, problem, bad in checks:
        idx = np.flatnonzero(bad)
        if idx.size and idx[0] < first:
            first, what = int(idx[0]), (name, problem)
    if what is not None:
        c.add(what[0], f"frame {first} {what[1]}", first)
    return times[:first], positions[:first]
