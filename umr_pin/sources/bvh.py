"""BVH motion files: parser, forward kinematics, unit / up-axis detection and heading.

A BVH file is a joint tree (``HIERARCHY``) and one line of channel values per frame (``MOTION``).

Parsing
    Every joint keeps its own channel list (the CMU files mix ``Zrotation Yrotation Xrotation`` on the
    legs with ``Zrotation Xrotation Yrotation`` on the arms), position channels may sit on any joint,
    ``End Site`` blocks become leaf joints named ``<parent>_end`` with no channels.  CRLF, mixed line
    endings and tabs are accepted.  Malformed input raises :class:`~umr_pin.errors.InputError` with the
    file, the 1-based line number and what was expected.

Kinematics (file frame, file units)
    Local rotation of joint j with rotation channels ``A1 A2 A3`` (in the listed order) and angles
    ``a1 a2 a3`` in degrees: ``R_j = R_A1(a1) @ R_A2(a2) @ R_A3(a3)`` (intrinsic rotations).
    Local translation ``t_j``: the joint's OFFSET, each component replaced by the joint's position
    channel on that axis when it has one (the convention of Blender's importer and of LAFAN1, whose
    non-root position channels repeat the offsets).  World pose, parents first::

        W_j = W_p @ R_j,    p_j = p_p + W_p @ t_j     (root: W = R, p = t)

    The rest pose is every channel at zero rotation: ``R_j = I``, ``t_j = OFFSET``.

World frame
    :meth:`BvhClip.to_world` maps the file frame to the project's z-up metre world
    (:mod:`umr_pin.conventions`) with a proper rotation ``A`` (3, 3) and the scale ``s`` metres per
    unit: ``p_world = s A p``, ``W_world = A W A^T`` (so the rest pose keeps identity world rotations and
    ``W_world(t) @ W_world_rest^T`` is the bone's rotation from rest, seen in the world).
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from umr_pin.conventions import UP, yup_to_zup
from umr_pin.errors import InputError
from umr_pin.io import atomic
from umr_pin.sources.skeleton_map import SkeletonMapping

log = logging.getLogger(__name__)

#: Channel names as written in BVH files (matched case-insensitively).
CHANNEL_NAMES: tuple[str, ...] = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CHANNEL_LOOKUP = {c.lower(): c for c in CHANNEL_NAMES}
_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}

#: Metres per unit of the CMU database: its ASF lengths are inches scaled by 0.45.
CMU_UNIT = 0.0254 / 0.45
#: Length units :func:`detect_units` chooses from (metres per unit).
UNIT_CANDIDATES: dict[str, float] = {
    "metres": 1.0,
    "feet": 0.3048,
    "cmu": CMU_UNIT,
    "inches": 0.0254,
    "centimetres": 0.01,
    "millimetres": 0.001,
}
#: Stature the unit choice assumes (metres): the closest candidate in log scale wins.
ASSUMED_HEIGHT = 1.70
#: Statures outside this range (metres) are logged as implausible after the unit choice.
PLAUSIBLE_HEIGHT = (1.0, 2.3)
#: Share of the stature between the lowest foot joint and the head joint (the rest is the skull
#: above the head joint and the sole below the toe joint).
HEAD_TO_TOE_SHARE = 0.85
#: A pose counts as upright when (head - feet) is this aligned with one axis (cosine) ...
_UPRIGHT_AXIS_COS = 0.85
#: ... and the trunk (head - hips) and the legs (hips - feet) point the same way (cosine).
_UPRIGHT_BODY_COS = 0.8
#: How many evenly spaced frames to try after the rest pose and frame 0 when looking for an upright pose.
_EXTRA_POSES = 8
#: Motion lines converted to numbers at a time while parsing.
_PARSE_BLOCK = 2048
#: Relative distance to an integer below which 1 / frame_time is snapped (".0083333" -> 120 fps).
_FPS_SNAP = 1e-4


@dataclass(frozen=True)
class BvhClip:
    """A parsed BVH file.

    Attributes:
        path: the file it came from.
        names: (J,) joint names in file order (parents before children); End Sites are ``<parent>_end``.
        parents: (J,) int parent index, -1 for a root.
        offsets: (J, 3) float OFFSET of each joint, file units, parent frame.
        channels: (J,) tuple of channel names per joint (``Xposition`` ... ``Zrotation``), file order.
        frame_time: seconds per frame as written in the file.
        motion: (T, C) float raw channel values (degrees and file units), C = sum of channel counts.
    """

    path: str
    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    frame_time: float
    motion: np.ndarray = field(repr=False)
    # Derived indices (columns of each joint's rotation / position channels), set in __post_init__.
    _rotation_groups: tuple = field(init=False, repr=False, compare=False)
    _position_index: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # Private read-only copies: the clip never aliases (or freezes) the caller's arrays.
        parents = np.array(self.parents, dtype=np.int64)
        offsets = np.array(self.offsets, dtype=float)
        motion = np.array(self.motion, dtype=float)
        J = len(self.names)
        for name, chans in zip(self.names, self.channels):
            if any(c not in CHANNEL_NAMES for c in chans) or len(set(chans)) != len(chans):
                raise InputError(f"{self.path}: joint {name!r} has channels {chans}, expected distinct names "
                                 f"from {', '.join(CHANNEL_NAMES)}")
        if not (self.frame_time > 0 and math.isfinite(self.frame_time)):
            raise InputError(f"{self.path}: frame_time must be a positive number of seconds, got {self.frame_time}")
        if parents.shape != (J,) or offsets.shape != (J, 3) or len(self.channels) != J:
            raise InputError(f"{self.path}: names, parents (J,), offsets (J, 3) and channels must agree on J = {J}")
        if np.any(parents >= np.arange(J)):
            raise InputError(f"{self.path}: every joint's parent must come before it in the joint list")
        n_channels = sum(len(c) for c in self.channels)
        if motion.ndim != 2 or motion.shape[1] != n_channels or motion.shape[0] == 0:
            raise InputError(f"{self.path}: motion must be (T >= 1, {n_channels}), got {motion.shape}")
        for arr in (parents, offsets, motion):
            arr.setflags(write=False)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "motion", motion)

        groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        pos_joint, pos_axis, pos_col = [], [], []
        col = 0
        for j, chans in enumerate(self.channels):
            seq, rot_cols = "", []
            for c in chans:
                if c.endswith("rotation"):
                    seq += c[0]
                    rot_cols.append(col)
                else:
                    pos_joint.append(j)
                    pos_axis.append(_AXIS_INDEX[c[0]])
                    pos_col.append(col)
                col += 1
            if seq:
                joints, cols = groups.setdefault(seq, ([], []))
                joints.append(j)
                cols.append(rot_cols)
        object.__setattr__(self, "_rotation_groups", tuple(
            (seq, np.array(joints), np.array(cols)) for seq, (joints, cols) in groups.items()))
        object.__setattr__(self, "_position_index", (np.array(pos_joint, dtype=np.int64),
                                                     np.array(pos_axis, dtype=np.int64),
                                                     np.array(pos_col, dtype=np.int64)))

    # ------------------------------------------------------------------ basic properties
    @property
    def n_frames(self) -> int:
        """Number of frames T."""
        return int(self.motion.shape[0])

    @property
    def n_joints(self) -> int:
        """Number of joints J (End Sites included)."""
        return len(self.names)

    @property
    def fps(self) -> float:
        """Frames per second, ``1 / frame_time``, snapped to an integer when within 0.01 % of it."""
        rate = 1.0 / self.frame_time
        nearest = round(rate)
        return float(nearest) if nearest > 0 and abs(rate - nearest) <= _FPS_SNAP * rate else rate

    def index(self, name: str) -> int:
        """Index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"{self.path}: no joint named {name!r}") from None

    def _motion_rows(self, frames: Sequence[int] | np.ndarray | slice | None) -> np.ndarray:
        if frames is None:
            return self.motion
        if isinstance(frames, slice):
            return self.motion[frames]
        ids = np.asarray(frames, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < -self.n_frames or ids.max() >= self.n_frames):
            raise IndexError(f"frame ids must lie in 0..{self.n_frames - 1}")
        return self.motion[ids]

    # ------------------------------------------------------------------ kinematics
    def local_rotations(self, frames: Sequence[int] | np.ndarray | slice | None = None) -> np.ndarray:
        """Local joint rotations (T, J, 3, 3) of ``frames`` (default all): ``R_A1 @ R_A2 @ R_A3`` per joint.

        Joints without rotation channels (End Sites, position-only joints) get the identity.
        """
        m = self._motion_rows(frames)
        T = len(m)
        R = np.broadcast_to(np.eye(3), (T, self.n_joints, 3, 3)).copy()
        for seq, joints, cols in self._rotation_groups:
            angles = np.deg2rad(m[:, cols])  # (T, nj, k)
            # Not scipy's Rotation.from_euler(seq.upper()) (same matrices): it costs ~2.5 us per rotation
            # here, 7 s for a ten-minute clip, against ~0.3 us for these closed-form products.
            mats = _axis_rotation(seq[0], angles[..., 0])
            for k in range(1, len(seq)):
                mats = mats @ _axis_rotation(seq[k], angles[..., k])
            R[:, joints] = mats
        return R

    def local_translations(self, frames: Sequence[int] | np.ndarray | slice | None = None) -> np.ndarray:
        """Local joint translations (T, J, 3), file units: OFFSET with position channels substituted."""
        m = self._motion_rows(frames)
        t = np.broadcast_to(self.offsets, (len(m), self.n_joints, 3)).copy()
        joints, axes, cols = self._position_index
        if joints.size:
            t[:, joints, axes] = m[:, cols]
        return t

    def fk(self, frames: Sequence[int] | np.ndarray | slice | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World joint positions (T, J, 3) and rotations (T, J, 3, 3) in the file's frame and units.

        Memory is about 250 bytes per joint and frame while computing: pass ``frames`` in chunks
        (a slice or index array) for long clips.
        """
        return self._chain(self.local_rotations(frames), self.local_translations(frames))

    def _chain(self, R_local: np.ndarray, t_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # Joint-major copies keep each joint's (T, 3, 3) block contiguous (3x faster products).
        Rl = np.ascontiguousarray(R_local.transpose(1, 0, 2, 3))
        tl = np.ascontiguousarray(t_local.transpose(1, 0, 2))
        W = np.empty_like(Rl)
        p = np.empty_like(tl)
        for j, parent in enumerate(self.parents):  # parents come first: one pass over joints
            if parent < 0:
                W[j] = Rl[j]
                p[j] = tl[j]
            else:
                np.matmul(W[parent], Rl[j], out=W[j])
                p[j] = p[parent] + np.einsum("tab,tb->ta", W[parent], tl[j])
        return np.ascontiguousarray(p.transpose(1, 0, 2)), np.ascontiguousarray(W.transpose(1, 0, 2, 3))

    def rest_world_rotations(self) -> np.ndarray:
        """World rotations (J, 3, 3) of the rest pose (every rotation channel zero): the identity."""
        return np.broadcast_to(np.eye(3), (self.n_joints, 3, 3)).copy()

    def rest_positions(self) -> np.ndarray:
        """Joint positions (J, 3) of the rest pose (zero rotations, OFFSETs as translations), file units."""
        p, _ = self._chain(self.rest_world_rotations()[None], self.offsets[None])
        return p[0]

    def rest_world_positions(self, metres_per_unit: float, up_axis: str,
                             heading: np.ndarray | None = None) -> np.ndarray:
        """Rest-pose joint positions (J, 3) in metres in the z-up world, ``s A p_rest`` (see :meth:`to_world`);
        the matching world rotations are the identity."""
        return float(metres_per_unit) * (self.rest_positions() @ world_rotation(up_axis, heading).T)

    def to_world(self, frames: Sequence[int] | np.ndarray | slice | None, metres_per_unit: float,
                 up_axis: str, heading: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World joint positions (T, J, 3) in metres and rotations (T, J, 3, 3) in the z-up world.

        ``p_world = s A p_file`` and ``W_world = A W_file A^T`` with ``A = heading @ up_rotation(up_axis)``
        (``heading``: optional (3, 3) yaw, e.g. from :func:`heading_alignment`) and ``s = metres_per_unit``.
        """
        A = world_rotation(up_axis, heading)
        p, W = self.fk(frames)
        return float(metres_per_unit) * (p @ A.T), A @ W @ A.T

    def descendants(self, j: int) -> np.ndarray:
        """Indices of joint ``j`` and every joint below it."""
        inside = np.zeros(self.n_joints, dtype=bool)
        inside[j] = True
        for k in range(j + 1, self.n_joints):
            if self.parents[k] >= 0 and inside[self.parents[k]]:
                inside[k] = True
        return np.flatnonzero(inside)


def _axis_rotation(axis: str, angle: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) by ``angle`` (...) radians about the coordinate axis ``'X'``, ``'Y'`` or ``'Z'``."""
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros(angle.shape + (3, 3))
    i = _AXIS_INDEX[axis]
    j, k = (i + 1) % 3, (i + 2) % 3  # (j, k) is right-handed after i: R maps e_j -> c e_j + s e_k
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., k, j] = s
    R[..., j, k] = -s
    return R


# ====================================================================== parsing
class _Tokens:
    """Whitespace tokens of the hierarchy section with their 1-based line numbers."""

    def __init__(self, lines: list[str], path: str) -> None:
        self.path = path
        self.items: list[tuple[str, int]] = []
        self.motion_line: int | None = None  # 0-based index of the MOTION line
        for i, line in enumerate(lines):
            words = line.split()
            if words and words[0].upper() == "MOTION":
                self.motion_line = i
                break
            self.items.extend((w, i + 1) for w in words)
        self.pos = 0
        self.last_line = self.items[-1][1] if self.items else 1

    def peek(self) -> tuple[str, int] | None:
        return self.items[self.pos] if self.pos < len(self.items) else None

    def take(self, expected: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            where = "the MOTION section" if self.motion_line is not None else "the end of the file"
            raise InputError(f"{self.path}, line {self.last_line}: the hierarchy is truncated, expected {expected} "
                             f"before {where}")
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.take(repr(word))
        if tok != word:
            raise InputError(f"{self.path}, line {line}: expected {word!r}, got {tok!r}")
        return line

    def number(self, what: str) -> float:
        tok, line = self.take(what)
        try:
            value = float(tok)
        except ValueError:
            raise InputError(f"{self.path}, line {line}: expected {what}, got {tok!r}") from None
        if not math.isfinite(value):
            raise InputError(f"{self.path}, line {line}: expected a finite {what}, got {tok!r}")
        return value

    def rest_of_line(self, line: int) -> list[str]:
        words = []
        while self.pos < len(self.items) and self.items[self.pos][1] == line and self.items[self.pos][0] != "{":
            words.append(self.items[self.pos][0])
            self.pos += 1
        return words


class _Hierarchy:
    def __init__(self, path: str) -> None:
        self.path = path
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[tuple[float, float, float]] = []
        self.channels: list[tuple[str, ...]] = []

    def add(self, name: str, parent: int) -> int:
        self.names.append(name)
        self.parents.append(parent)
        self.offsets.append((0.0, 0.0, 0.0))
        self.channels.append(())
        return len(self.names) - 1


def _parse_offset(tokens: _Tokens) -> tuple[float, float, float]:
    return (tokens.number("an OFFSET x value"), tokens.number("an OFFSET y value"),
            tokens.number("an OFFSET z value"))


def _parse_channels(tokens: _Tokens, joint: str, line: int) -> tuple[str, ...]:
    count_tok, count_line = tokens.take("a channel count")
    if not count_tok.isdigit():
        raise InputError(f"{tokens.path}, line {count_line}: expected a channel count after CHANNELS, got {count_tok!r}")
    chans = []
    for _ in range(int(count_tok)):
        tok, tok_line = tokens.take(f"{count_tok} channel names for joint {joint!r}")
        name = _CHANNEL_LOOKUP.get(tok.lower())
        if name is None:
            raise InputError(f"{tokens.path}, line {tok_line}: expected a channel name ({', '.join(CHANNEL_NAMES)}) "
                             f"for joint {joint!r}, got {tok!r}")
        if name in chans:
            raise InputError(f"{tokens.path}, line {tok_line}: channel {name} appears twice on joint {joint!r}")
        chans.append(name)
    return tuple(chans)


def _parse_end_site(tokens: _Tokens, hier: _Hierarchy, parent: int, line: int) -> None:
    tokens.expect("Site")
    base = f"{hier.names[parent]}_end"
    name, k = base, 1
    while name in hier.names:
        name, k = f"{base}{k}", k + 1
    j = hier.add(name, parent)
    tokens.expect("{")
    tokens.expect("OFFSET")
    hier.offsets[j] = _parse_offset(tokens)
    tokens.expect("}")


def _parse_joint(tokens: _Tokens, hier: _Hierarchy, parent: int, keyword: str, line: int) -> None:
    words = tokens.rest_of_line(line)
    if not words:
        raise InputError(f"{tokens.path}, line {line}: expected a joint name after {keyword}")
    name = " ".join(words)
    if name in hier.names:
        raise InputError(f"{tokens.path}, line {line}: joint name {name!r} is used twice")
    j = hier.add(name, parent)
    tokens.expect("{")
    seen_offset = seen_channels = False
    while True:
        tok, tok_line = tokens.take(f"'}}' closing joint {name!r}")
        if tok == "OFFSET":
            hier.offsets[j] = _parse_offset(tokens)
            seen_offset = True
        elif tok == "CHANNELS":
            hier.channels[j] = _parse_channels(tokens, name, tok_line)
            seen_channels = True
        elif tok == "JOINT":
            _parse_joint(tokens, hier, j, "JOINT", tok_line)
        elif tok == "End":
            _parse_end_site(tokens, hier, j, tok_line)
        elif tok == "}":
            break
        else:
            raise InputError(f"{tokens.path}, line {tok_line}: expected OFFSET, CHANNELS, JOINT, End Site or '}}' "
                             f"inside joint {name!r}, got {tok!r}")
    if not seen_offset or not seen_channels:
        missing = "OFFSET" if not seen_offset else "CHANNELS"
        raise InputError(f"{tokens.path}, line {line}: joint {name!r} has no {missing} line")


def _parse_hierarchy(lines: list[str], path: str) -> tuple[_Hierarchy, int]:
    tokens = _Tokens(lines, path)
    hier = _Hierarchy(path)
    tokens.expect("HIERARCHY")
    tok, line = tokens.take("ROOT")
    if tok != "ROOT":
        raise InputError(f"{path}, line {line}: expected ROOT after HIERARCHY, got {tok!r}")
    _parse_joint(tokens, hier, -1, "ROOT", line)
    while tokens.peek() is not None:
        tok, line = tokens.take("ROOT or MOTION")
        if tok != "ROOT":
            raise InputError(f"{path}, line {line}: expected ROOT or MOTION after the closing '}}' of a root, "
                             f"got {tok!r}")
        _parse_joint(tokens, hier, -1, "ROOT", line)
    if tokens.motion_line is None:
        raise InputError(f"{path}, line {len(lines)}: the file is truncated, expected a MOTION section "
                         "after the hierarchy")
    return hier, tokens.motion_line


def _header_value(lines: list[str], i: int, label: str, path: str) -> tuple[str, int]:
    """Value after ``label:`` on the next non-blank line at or after index ``i``; returns (value, next index)."""
    while i < len(lines) and not lines[i].strip():
        i += 1
    if i >= len(lines):
        raise InputError(f"{path}, line {len(lines)}: the file is truncated, expected a '{label}:' line")
    head, sep, value = lines[i].partition(":")
    if not sep or " ".join(head.split()).lower() != label.lower() or not value.strip():
        raise InputError(f"{path}, line {i + 1}: expected '{label}: <value>', got {lines[i].strip()!r}")
    return value.strip(), i + 1


def _parse_motion(lines: list[str], motion_line: int, n_channels: int, path: str) -> tuple[np.ndarray, float]:
    extra = lines[motion_line].split()[1:]
    if extra:
        raise InputError(f"{path}, line {motion_line + 1}: expected MOTION alone on its line")
    frames_text, i = _header_value(lines, motion_line + 1, "Frames", path)
    if not frames_text.isdigit():
        raise InputError(f"{path}, line {i}: expected a whole number of frames, got {frames_text!r}")
    n_frames = int(frames_text)
    if n_frames == 0:
        raise InputError(f"{path}, line {i}: the clip has zero frames, expected at least one")
    time_text, i = _header_value(lines, i, "Frame Time", path)
    try:
        frame_time = float(time_text)
    except ValueError:
        raise InputError(f"{path}, line {i}: expected a frame time in seconds, got {time_text!r}") from None
    if not (frame_time > 0 and math.isfinite(frame_time)):
        raise InputError(f"{path}, line {i}: expected a positive frame time in seconds, got {time_text!r}")

    motion = np.empty((n_frames, n_channels))
    block: list[list[str]] = []
    block_lines: list[int] = []
    row = 0

    def flush() -> None:
        nonlocal row
        try:
            values = np.array(block, dtype=float)
        except ValueError:
            for k, words in zip(block_lines, block):
                for w in words:
                    try:
                        float(w)
                    except ValueError:
                        raise InputError(f"{path}, line {k}: expected a number, got {w!r}") from None
            raise
        bad = ~np.isfinite(values).all(axis=1)
        if bad.any():
            k = block_lines[int(np.argmax(bad))]
            raise InputError(f"{path}, line {k}: expected finite channel values, got NaN or infinity")
        motion[row:row + len(block)] = values
        row += len(block)
        block.clear()
        block_lines.clear()

    last = i
    for k, line in enumerate(lines[i:], start=i + 1):
        words = line.split()
        if not words:
            continue
        if len(words) != n_channels:
            raise InputError(f"{path}, line {k}: expected {n_channels} channel values (as the hierarchy declares), "
                             f"got {len(words)}")
        if row + len(block) == n_frames:
            raise InputError(f"{path}, line {k}: 'Frames: {n_frames}' disagrees with the motion lines, "
                             f"this is line {n_frames + 1} of motion")
        block.append(words)
        block_lines.append(k)
        last = k
        if len(block) == _PARSE_BLOCK:  # bounded memory: strings of one block at a time
            flush()
    if block:
        flush()
    if row != n_frames:
        raise InputError(f"{path}, line {last}: 'Frames: {n_frames}' disagrees with the {row} motion lines "
                         "in the file")
    return motion, frame_time


def read_bvh(path: str | os.PathLike) -> BvhClip:
    """Parse a BVH file into a :class:`BvhClip` (see the module docstring for the accepted syntax)."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the BVH file ({exc.strerror or exc})") from None
    lines = text.splitlines()  # handles \n, \r\n and mixed line endings
    hier, motion_line = _parse_hierarchy(lines, str(path))
    n_channels = sum(len(c) for c in hier.channels)
    if n_channels == 0:
        raise InputError(f"{path}, line {motion_line + 1}: the hierarchy declares no channels, expected at least one")
    motion, frame_time = _parse_motion(lines, motion_line, n_channels, str(path))
    clip = BvhClip(path=str(path), names=tuple(hier.names), parents=np.array(hier.parents, dtype=np.int64),
                   offsets=np.array(hier.offsets, dtype=float), channels=tuple(hier.channels),
                   frame_time=frame_time, motion=motion)
    log.debug("read %s: %d joints, %d channels, %d frames at %.4g fps", path, clip.n_joints, n_channels,
              clip.n_frames, clip.fps)
    return clip


def write_bvh(clip: BvhClip, path: str | os.PathLike, digits: int = 6) -> None:
    """Write ``clip`` as a BVH file (atomically); End Sites (leaf joints without channels) are written back
    as ``End Site`` blocks.  ``read_bvh(path)`` gives the same clip up to ``digits`` decimals."""
    children: list[list[int]] = [[] for _ in clip.names]
    for j, p in enumerate(clip.parents):
        if p >= 0:
            children[p].append(j)
    out = ["HIERARCHY"]
    fmt = f"{{:.{digits}f}}"

    def offset(j: int) -> str:
        return "OFFSET " + " ".join(fmt.format(v) for v in clip.offsets[j])

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        if not clip.channels[j] and not children[j] and clip.parents[j] >= 0:
            out.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\t{offset(j)}", f"{pad}}}"])
            return
        out.append(f"{pad}{'ROOT' if clip.parents[j] < 0 else 'JOINT'} {clip.names[j]}")
        out.extend([f"{pad}{{", f"{pad}\t{offset(j)}",
                    f"{pad}\tCHANNELS {len(clip.channels[j])} {' '.join(clip.channels[j])}".rstrip()])
        for c in children[j]:
            emit(c, depth + 1)
        out.append(f"{pad}}}")

    for j in np.flatnonzero(clip.parents < 0):
        emit(int(j), 0)
    out += ["MOTION", f"Frames: {clip.n_frames}", f"Frame Time: {clip.frame_time:.9g}"]
    out += [" ".join(fmt.format(v) for v in row) for row in clip.motion]
    atomic.write_text(path, "\n".join(out) + "\n")


# ====================================================================== world frame, units, heading
def parse_up_axis(up_axis: str) -> np.ndarray:
    """Unit vector (3,) of an up axis written ``'x'``, ``'+y'``, ``'-z'`` ... (case-insensitive)."""
    text = str(up_axis).strip().lower()
    sign = -1.0 if text.startswith("-") else 1.0
    axis = text.lstrip("+-")
    if axis not in ("x", "y", "z") or len(text) - len(axis) > 1:
        raise InputError(f"up axis {up_axis!r} is not one of 'x', 'y', 'z', optionally signed ('-y')")
    v = np.zeros(3)
    v["xyz".index(axis)] = sign
    return v


def up_axis_name(v: np.ndarray) -> str:
    """Name ('x', 'y', 'z', '-x', '-y', '-z') of the signed coordinate axis closest to ``v`` (3,)."""
    k = int(np.argmax(np.abs(v)))
    return ("-" if v[k] < 0 else "") + "xyz"[k]


def up_rotation(up_axis: str) -> np.ndarray:
    """Proper rotation A (3, 3) from a file frame whose up is ``up_axis`` to the z-up world (A up = +z).

    ``'y'``: :func:`umr_pin.conventions.yup_to_zup` (x'=x, y'=-z, z'=y); ``'z'``: identity; ``'x'``: the
    cyclic permutation x'=y, y'=z, z'=x; a negative axis adds a half turn about the world x axis.
    """
    v = parse_up_axis(up_axis)
    k = int(np.argmax(np.abs(v)))
    x_up = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])  # x'=y, y'=z, z'=x
    A = [x_up, yup_to_zup(), np.eye(3)][k]
    if v[k] < 0:
        A = np.diag([1.0, -1.0, -1.0]) @ A
    return A


def world_rotation(up_axis: str, heading: np.ndarray | None = None) -> np.ndarray:
    """File-to-world rotation A (3, 3) = ``heading @ up_rotation(up_axis)`` (``heading`` defaults to I)."""
    A = up_rotation(up_axis)
    return A if heading is None else np.asarray(heading, dtype=float) @ A


def _bone(clip: BvhClip, mapping: SkeletonMapping, canonical: str) -> int:
    return clip.index(mapping.canonical_to_source[canonical])


def _upright(pose: np.ndarray, hips: int, head: int, feet: list[int], up: np.ndarray | None) -> np.ndarray | None:
    """Signed up axis (3,) of ``pose`` (J, 3) when it stands upright, else ``None``."""
    foot = pose[feet].mean(axis=0)
    body = pose[head] - foot
    trunk, legs = pose[head] - pose[hips], pose[hips] - foot
    n_body, n_trunk, n_legs = np.linalg.norm(body), np.linalg.norm(trunk), np.linalg.norm(legs)
    if min(n_body, n_trunk, n_legs) <= 0 or trunk @ legs < _UPRIGHT_BODY_COS * n_trunk * n_legs:
        return None
    axis = parse_up_axis(up_axis_name(body)) if up is None else up
    return axis if body @ axis >= _UPRIGHT_AXIS_COS * n_body else None


def detect_units(clip: BvhClip, mapping: SkeletonMapping, unit: float | None = None,
                 up: str | None = None) -> tuple[float, str]:
    """Metres per file unit and the file's up axis, from the skeleton; ``unit`` / ``up`` overrides win.

    The up axis is the signed coordinate axis from the feet to the head in the first upright pose among
    the rest pose, frame 0 and a few evenly spaced frames (upright: head - feet within ~32 deg of one
    axis and trunk and legs pointing the same way).  The stature in file units is
    ``h = (head - lowest foot joint) . up / HEAD_TO_TOE_SHARE``; the unit is the candidate of
    :data:`UNIT_CANDIDATES` whose stature ``h * unit`` is closest to :data:`ASSUMED_HEIGHT` in log scale.

    Returns:
        ``(metres_per_unit, up_axis)`` with ``up_axis`` one of 'x', 'y', 'z', '-x', '-y', '-z'.
    """
    up_vec = None if up is None else parse_up_axis(up)
    if unit is not None and not (float(unit) > 0 and math.isfinite(float(unit))):
        raise InputError(f"{clip.path}: unit override must be a positive number of metres per unit, got {unit!r}")
    if unit is not None and up_vec is not None:
        return float(unit), up_axis_name(up_vec)

    hips = _bone(clip, mapping, "Hips")
    head = _bone(clip, mapping, "Head")
    feet = [_bone(clip, mapping, f"{side}Foot") for side in ("Left", "Right")]
    foot_joints = np.concatenate([clip.descendants(f) for f in feet])
    extra = np.unique(np.linspace(0, clip.n_frames - 1, _EXTRA_POSES).astype(np.int64))
    poses = [("rest pose", clip.rest_positions()), ("frame 0", clip.fk([0])[0][0])]
    poses += [(f"frame {k}", pose) for k, pose in zip(extra, clip.fk(extra)[0])]
    for label, pose in poses:
        axis = _upright(pose, hips, head, feet, up_vec)
        if axis is not None:
            break
    else:
        raise InputError(f"{clip.path}: found no upright pose to tell the up axis and unit from; "
                         "pass the up axis (up=) and metres per unit (unit=) explicitly")
    up_name = up_axis_name(axis)
    if unit is not None:
        return float(unit), up_name
    height = float(np.max((pose[head] - pose[foot_joints]) @ axis)) / HEAD_TO_TOE_SHARE
    names = list(UNIT_CANDIDATES)
    scores = [abs(math.log(height * UNIT_CANDIDATES[n] / ASSUMED_HEIGHT)) if height > 0 else math.inf for n in names]
    best = names[int(np.argmin(scores))]
    metres = height * UNIT_CANDIDATES[best]
    if not PLAUSIBLE_HEIGHT[0] <= metres <= PLAUSIBLE_HEIGHT[1]:
        log.warning("%s: stature %.2f m in %s is implausible for an adult; pass unit= to override",
                    clip.path, metres, best)
    log.info("%s: up axis %s, unit %s (%.5g m), stature %.2f m from the %s", clip.path, up_name, best,
             UNIT_CANDIDATES[best], metres, label)
    return UNIT_CANDIDATES[best], up_name


def facing_direction(clip: BvhClip, mapping: SkeletonMapping, up_axis: str, frame: int = 0) -> np.ndarray:
    """Horizontal unit forward direction (3,) of ``frame`` in the z-up world.

    From the hips' left-right axis: ``left = p(LeftUpLeg) - p(RightUpLeg)`` (world, horizontal part),
    ``forward = left x up`` (right-handed: forward x, left y, up z).
    """
    p, _ = clip.to_world([frame], 1.0, up_axis)
    left = p[0, _bone(clip, mapping, "LeftUpLeg")] - p[0, _bone(clip, mapping, "RightUpLeg")]
    left = left - (left @ UP) * UP
    norm = np.linalg.norm(left)
    if norm <= 0:
        raise InputError(f"{clip.path}: the hips have no horizontal left-right axis at frame {frame}")
    return np.cross(left / norm, UP)


def heading_alignment(clip: BvhClip, mapping: SkeletonMapping, up_axis: str, frame: int = 0) -> np.ndarray:
    """Yaw rotation (3, 3) about world z that turns the facing direction of ``frame`` onto +x.

    Pass it as ``heading`` to :meth:`BvhClip.to_world`.
    """
    f = facing_direction(clip, mapping, up_axis, frame)
    yaw = math.atan2(f[1], f[0])
    c, s = math.cos(-yaw), math.sin(-yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
