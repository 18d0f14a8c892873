"""Mesh-sequence source: posed meshes of one topology over time, from an ``.npz`` or a folder of OBJ/PLY.

``.npz`` keys:
    ``vertices`` (T, V, 3) float, metres; ``faces`` (F, 3) int; optional ``template`` (V, 3) (default:
    frame 0), ``segments`` (V,) segment names or label ints of :data:`umr_pin.sources.segments.SEGMENTS`,
    ``fps`` (scalar), ``up`` ("y" or "z").

Folder:
    every ``*.obj`` / ``*.ply`` file, in natural name order (``f2`` before ``f10``), one frame each, all
    with frame 0's topology; loaded with trimesh ``process=False, maintain_order=True`` so the vertex
    order of the file is kept.  Folders carry no segments (``segments=None``: Stage II then uses the
    reference's "uniform" mode).

World frame: a y-up sequence (``up="y"``, from the argument or the npz) is turned to z-up with
:func:`umr_pin.conventions.yup_to_zup`; nothing else is moved.  The sequence is taken as given in
metres, facing +x at frame 0, on the floor z = 0: it is not re-grounded or turned, because a bare mesh
has no skeleton to tell its heading.  The template is shifted vertically only, to stand on z = 0.

Memory: frames are read on demand, per chunk.
    * ``np.savez`` (uncompressed) files: ``vertices`` is memory-mapped in place, so any frame order is
      cheap.  (``np.load(mmap_mode='r')`` does not map npz members; the member's offset inside the zip
      is found here instead.)
    * ``np.savez_compressed`` files: ``vertices`` is decompressed as a stream; reading forward is cheap,
      but jumping back restarts decompression from the start of the member.  Store long sequences
      uncompressed.
    * Folders: each chunk loads just its files.  A file whose topology differs from frame 0 raises
      :class:`InputError` naming it when its frame is first read.
"""

from __future__ import annotations

import hashlib
import io
import logging
import re
import struct
import zipfile
from pathlib import Path

import numpy as np

from umr_pin.conventions import yup_to_zup
from umr_pin.errors import InputError
from umr_pin.sources.motion import SurfaceMotion
from umr_pin.sources.segments import INDEX, SEGMENTS

__all__ = ["mesh_sequence_surface_motion"]

log = logging.getLogger(__name__)

#: Frame rate assumed when neither the argument nor the file gives one.
DEFAULT_FPS = 30.0
#: Mesh files a folder sequence is made of.
MESH_SUFFIXES = (".obj", ".ply")
_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature, 22 bytes, file-name length, extra length
_ZIP_LOCAL_SIGNATURE = b"PK\x03\x04"


def _read_npy_header(fh) -> tuple[tuple[int, ...], bool, np.dtype]:
    version = np.lib.format.read_magic(fh)
    reader = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return reader(fh)


class _NpzFrames:
    """On-demand frames of a (T, V, 3) member of an npz (memory-mapped when stored uncompressed)."""

    def __init__(self, path: Path, key: str) -> None:
        self.path, self.key = path, key
        self._zip = zipfile.ZipFile(path)
        self._info = self._zip.getinfo(key + ".npy")
        self._stream = None
        self._stream_frame = 0
        with self._zip.open(self._info) as raw:
            fh = io.BufferedReader(raw)
            self.shape, self._fortran, self.dtype = _read_npy_header(fh)
            header_len = fh.tell()
        if len(self.shape) != 3 or self.shape[2] != 3:
            raise InputError(f"{path}: '{key}' must be (T, V, 3), got shape {self.shape}")
        if self.dtype.hasobject or self.dtype.kind not in "fiu":
            raise InputError(f"{path}: '{key}' must hold numbers, got dtype {self.dtype}")
        self._frame_bytes = int(self.shape[1]) * 3 * self.dtype.itemsize
        self._memmap = None
        if self._info.compress_type == zipfile.ZIP_STORED:
            with open(path, "rb") as fh:
                fh.seek(self._info.header_offset)
                sig, name_len, extra_len = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
            if sig == _ZIP_LOCAL_SIGNATURE:
                offset = self._info.header_offset + _LOCAL_HEADER.size + name_len + extra_len + header_len
                self._memmap = np.memmap(path, dtype=self.dtype, mode="r", offset=offset, shape=self.shape,
                                         order="F" if self._fortran else "C")
        if self._memmap is None and self._fortran:
            log.warning("%s: '%s' is compressed and in Fortran order; it is read whole into memory", path, key)
            with self._zip.open(self._info) as raw:
                fh = io.BufferedReader(raw)
                _read_npy_header(fh)
                flat = np.frombuffer(fh.read(), dtype=self.dtype)
            self._memmap = flat.reshape(self.shape, order="F")
        self.mapped = self._memmap is not None

    @property
    def n_frames(self) -> int:
        return int(self.shape[0])

    def _read_run(self, start: int, stop: int) -> np.ndarray:
        if self._stream is None or start < self._stream_frame:
            if self._stream is not None:
                self._stream.close()
            self._stream = io.BufferedReader(self._zip.open(self._info))
            _read_npy_header(self._stream)
            self._stream_frame = 0
        skip = (start - self._stream_frame) * self._frame_bytes
        while skip > 0:  # forward seek of a compressed member = decompress and discard
            skip -= len(self._stream.read(min(skip, 1 << 24)))
        data = self._stream.read((stop - start) * self._frame_bytes)
        self._stream_frame = stop
        return np.frombuffer(data, dtype=self.dtype).reshape(stop - start, self.shape[1], 3)

    def read(self, ids: np.ndarray) -> np.ndarray:
        """Frames (len(ids), V, 3) float64 in the order of ``ids``."""
        ids = np.asarray(ids, dtype=np.int64)
        if self._memmap is not None:
            return np.asarray(self._memmap[ids], dtype=float)
        uniq, inverse = np.unique(ids, return_inverse=True)
        breaks = np.flatnonzero(np.diff(uniq) != 1) + 1
        runs = np.split(uniq, breaks)
        out = np.concatenate([self._read_run(int(r[0]), int(r[-1]) + 1) for r in runs if len(r)])
        return np.asarray(out[inverse], dtype=float)


def _natural_key(path: Path) -> list:
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def _load_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    try:
        mesh = trimesh.load(path, process=False, maintain_order=True, force="mesh")
    except Exception as exc:  # trimesh raises many types on malformed files
        raise InputError(f"cannot read mesh file {path} ({exc}); expected an OBJ or PLY triangle mesh") from exc
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64)
    verts = np.asarray(getattr(mesh, "vertices", np.zeros((0, 3))), dtype=float)
    if len(verts) == 0 or faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise InputError(f"mesh file {path} holds no triangles; expected an OBJ or PLY triangle mesh")
    return verts, faces


class _FolderFrames:
    """On-demand frames of a folder of OBJ/PLY files sharing frame 0's topology."""

    def __init__(self, folder: Path) -> None:
        self.files = sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in MESH_SUFFIXES),
                            key=_natural_key)
        if not self.files:
            raise InputError(f"mesh sequence folder {folder} holds no .obj or .ply files")
        self.first, self.faces = _load_mesh(self.files[0])

    @property
    def n_frames(self) -> int:
        return len(self.files)

    def read(self, ids: np.ndarray) -> np.ndarray:
        out = np.empty((len(ids), len(self.first), 3))
        for k, i in enumerate(np.asarray(ids, dtype=np.int64)):
            verts, faces = _load_mesh(self.files[i]) if i else (self.first, self.faces)
            if verts.shape != self.first.shape or not np.array_equal(faces, self.faces):
                raise InputError(f"mesh file {self.files[i]} has {len(verts)} vertices and {len(faces)} faces "
                                 f"with a different topology from {self.files[0].name} ({len(self.first)} "
                                 f"vertices, {len(self.faces)} faces); a sequence needs one topology")
            out[k] = verts
        return out


def _hash_files(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for p in paths:
        h.update(p.name.encode())
        with open(p, "rb") as fh:
            h.update(hashlib.file_digest(fh, "sha256").digest())
    return h.hexdigest()


def _segment_labels(raw: np.ndarray, n_vertices: int, path: Path) -> np.ndarray:
    raw = np.asarray(raw)
    if raw.shape != (n_vertices,):
        raise InputError(f"{path}: 'segments' must be ({n_vertices},), got shape {raw.shape}")
    if raw.dtype.kind in "US":
        names = [s.decode() if isinstance(s, bytes) else str(s) for s in raw]
        unknown = sorted(set(names) - set(INDEX))
        if unknown:
            raise InputError(f"{path}: 'segments' holds unknown names {unknown[:5]}; expected names of "
                             f"umr_pin.sources.segments.SEGMENTS")
        return np.array([INDEX[s] for s in names], dtype=np.int64)
    if raw.dtype.kind in "iu":
        if raw.size and (raw.min() < 0 or raw.max() >= len(SEGMENTS)):
            raise InputError(f"{path}: 'segments' labels must lie in 0..{len(SEGMENTS) - 1}")
        return raw.astype(np.int64)
    raise InputError(f"{path}: 'segments' must hold segment names or int labels, got dtype {raw.dtype}")


def _as_str(value: np.ndarray) -> str:
    v = np.asarray(value).reshape(-1)[0] if np.asarray(value).size else ""
    return (v.decode() if isinstance(v, bytes) else str(v)).strip().lower()


def _small_npz_arrays(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: np.asarray(z[k]) for k in keys if k in z.files}
    except ValueError as exc:  # an object (pickled) member
        raise InputError(f"{path}: a member is stored as pickled objects ({exc}); store segments as fixed-width "
                         "strings or ints") from exc


def mesh_sequence_surface_motion(path: str | Path, up: str | None = None, fps: float | None = None) -> SurfaceMotion:
    """A :class:`SurfaceMotion` from an ``.npz`` mesh sequence or a folder of OBJ/PLY frames.

    Args:
        path: the ``.npz`` file or the folder (module docstring).
        up: "y" or "z" to override the file's ``up`` (default "z").
        fps: frames per second, overriding the file's ``fps`` (default 30, logged).

    Raises:
        InputError: missing file or key, wrong shapes, topology change (naming the file), NaN frames.
    """
    path = Path(path)
    if up is not None and up not in ("y", "z"):
        raise InputError(f"up must be 'y' or 'z', got {up!r}")
    if path.is_dir():
        frames = _FolderFrames(path)
        faces, first, segments, meta = frames.faces, frames.first, None, {}
        template = first
        fmt, digest = "mesh_folder", _hash_files(frames.files)
    elif path.is_file() and path.suffix.lower() == ".npz":
        try:
            with zipfile.ZipFile(path) as zf:
                names = zf.namelist()
        except zipfile.BadZipFile as exc:
            raise InputError(f"{path}: not a readable .npz file ({exc})") from exc
        for key in ("vertices", "faces"):
            if key + ".npy" not in names:
                raise InputError(f"mesh sequence {path} has no key '{key}'; expected 'vertices' (T, V, 3) and "
                                 "'faces' (F, 3)")
        frames = _NpzFrames(path, "vertices")
        meta = _small_npz_arrays(path, ("faces", "template", "segments", "fps", "up"))
        faces = meta["faces"]
        if faces.ndim != 2 or faces.shape[1] != 3 or faces.dtype.kind not in "iu":
            raise InputError(f"{path}: 'faces' must be (F, 3) ints, got {faces.dtype} shape {faces.shape}")
        faces = faces.astype(np.int64)
        if frames.n_frames == 0:
            raise InputError(f"{path}: 'vertices' has zero frames")
        template = meta["template"] if "template" in meta else frames.read(np.array([0]))[0]
        template = np.asarray(template, dtype=float)
        if template.shape != (frames.shape[1], 3):
            raise InputError(f"{path}: 'template' must be ({frames.shape[1]}, 3) like the frames, got "
                             f"{template.shape}")
        segments = None if "segments" not in meta else _segment_labels(meta["segments"], len(template), path)
        fmt, digest = "mesh_npz", _hash_files([path])
    else:
        raise InputError(f"mesh sequence {path} does not exist or is not an .npz file or a folder of OBJ/PLY files")

    if up is None:
        up = _as_str(meta["up"]) if "up" in meta else "z"
        if up not in ("y", "z"):
            raise InputError(f"{path}: 'up' must be 'y' or 'z', got {up!r}")
    if fps is None:
        if "fps" in meta:
            fps = float(np.asarray(meta["fps"], dtype=float).reshape(-1)[0])
        else:
            log.warning("%s gives no fps; assuming %g fps", path, DEFAULT_FPS)
            fps = DEFAULT_FPS
    R = yup_to_zup() if up == "y" else np.eye(3)
    template = template @ R.T
    template = template - np.array([0.0, 0.0, template[:, 2].min()])

    def pose_fn(ids: np.ndarray) -> np.ndarray:
        ids = np.asarray(ids, dtype=np.int64)
        verts = frames.read(ids)
        bad = ~np.isfinite(verts).all(axis=(1, 2))
        if bad.any():
            raise InputError(f"{path}: frame {int(ids[np.argmax(bad)])} holds NaN or infinite vertices")
        return verts @ R.T

    provenance = {"path": str(path), "format": fmt, "hash": digest, "up": up,
                  "memory_mapped": bool(getattr(frames, "mapped", False))}
    return SurfaceMotion(template=template, faces=faces, segments=segments, fps=fps, n_frames=frames.n_frames,
                         pose_fn=pose_fn, provenance=provenance)
