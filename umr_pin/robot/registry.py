"""The robot registry: one small TOML file per robot in ``robots/``.

A registry file::

    id = "g1"                                   # what users pass as --robot
    name = "Unitree G1 29-dof"
    [description]
    package = "example-robot-data"              # a pip distribution that ships the description ...
    path = "robots/g1_description/urdf/g1_29dof_rev_1_0.urdf"   # ... and the file inside its data root
    # file = "my_robot/robot.urdf"              # or a file path, relative to this TOML
    # package_dirs = ["../share"]               # optional extra folders for package:// URIs
    [frame]                                     # axes of the description's root frame (default z up, x forward)
    up = "z"
    forward = "x"
    [tpose]                                     # optional joint values (rad); missing joints use the automatic T-pose
    left_shoulder_roll_joint = 1.5708
    [joint_limits]                              # optional [lo, hi] overrides, intersected with the model's
    left_knee_joint = [0.1, inf]
    [self_collision]
    exclude = [["left_hip_link", "pelvis"]]     # extra link pairs never checked for self-collision

Unknown keys are errors.  A robot given as a path to a URDF/MJCF file needs no registry entry.
"""

from __future__ import annotations

import importlib.metadata
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from umr_pin.errors import ConfigError, RobotNotFoundError
from umr_pin.paths import repo_root

#: Where each supported pip distribution keeps its robot descriptions, and the ``package_dirs``
#: Pinocchio needs to resolve ``package://`` URIs (pitfall 1 of the design notes).
_PACKAGE_ROOTS: dict[str, tuple[str, tuple[str, ...]]] = {
    # distribution: (data root inside site-packages, package_dirs relative to site-packages)
    "example-robot-data": ("cmeel.prefix/share/example-robot-data", ("cmeel.prefix/share",)),
    "fourier-robot-descriptions": (
        "fourier_robot_descriptions/assets",
        ("fourier_robot_descriptions/assets", "fourier_robot_descriptions/assets/urdf",
         "fourier_robot_descriptions"),
    ),
}

_AXES = ("x", "y", "z", "-x", "-y", "-z")
_TOP_KEYS = {"id", "name", "description", "frame", "tpose", "joint_limits", "self_collision", "notes"}


@dataclass(frozen=True)
class RobotSpec:
    """Everything needed to build a :class:`~umr_pin.robot.model.RobotModel`.

    Attributes:
        id: registry id, or the description file's stem for a robot given by path.
        name: human-readable name.
        description: absolute path of the URDF or MJCF file.
        package_dirs: folders Pinocchio searches for ``package://`` meshes.
        up, forward: the description root frame's up and forward axes (``"x"``, ``"-y"`` ...).
        tpose: joint name -> angle (rad) for the T-pose; joints not named come from the automatic T-pose.
        joint_limits: joint name -> (lo, hi) overrides, intersected with the model's limits.
        collision_exclude: extra link pairs excluded from self-collision.
        config_path: the registry TOML, if any.
    """

    id: str
    name: str
    description: Path
    package_dirs: tuple[Path, ...] = ()
    up: str = "z"
    forward: str = "x"
    tpose: dict[str, float] = field(default_factory=dict)
    joint_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    collision_exclude: tuple[tuple[str, str], ...] = ()
    config_path: Path | None = None

    @property
    def format(self) -> str:
        """``"urdf"`` or ``"mjcf"``, from the file suffix."""
        return "mjcf" if self.description.suffix.lower() == ".xml" else "urdf"


def default_package_dirs(path: Path, extra: tuple[Path, ...] = ()) -> tuple[Path, ...]:
    """Folders searched for ``package://NAME/...`` and relative mesh paths of a description at ``path``.

    ``extra`` first, then ``$ROS_PACKAGE_PATH``, then the file's folder and its five nearest ancestors
    (so ``package://example-robot-data/robots/...`` resolves from inside that tree).
    """
    ros = [Path(p) for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return tuple(extra) + tuple(ros) + tuple(path.parents[: min(6, len(path.parents))])


def robots_dir() -> Path:
    """The registry folder: ``$UMR_PIN_ROBOTS`` or ``<checkout>/robots``."""
    env = os.environ.get("UMR_PIN_ROBOTS")
    return Path(env) if env else repo_root() / "robots"


def _site_path(dist: str, rel: str, cfg: Path) -> Path:
    try:
        d = importlib.metadata.distribution(dist)
    except importlib.metadata.PackageNotFoundError:
        raise ConfigError(f"{cfg}: description package '{dist}' is not installed (pip install {dist})") from None
    return Path(str(d.locate_file(rel)))


def _parse_limits(raw: dict, cfg: Path) -> dict[str, tuple[float, float]]:
    out = {}
    for joint, pair in raw.items():
        if not (isinstance(pair, list) and len(pair) == 2):
            raise ConfigError(f"{cfg}: joint_limits.{joint} must be [lo, hi], got {pair!r}")
        try:
            lo, hi = (float(v) for v in pair)  # TOML inf, or the strings "inf" / "-inf"
        except ValueError:
            raise ConfigError(f"{cfg}: joint_limits.{joint} = {pair!r} must hold numbers or 'inf'") from None
        if math.isnan(lo) or math.isnan(hi) or lo > hi:
            raise ConfigError(f"{cfg}: joint_limits.{joint} = {pair!r} is not an interval lo <= hi")
        out[joint] = (lo, hi)
    return out


def load_spec(cfg: Path) -> RobotSpec:
    """Read one registry TOML into a :class:`RobotSpec` (raises ConfigError naming the file)."""
    cfg = Path(cfg)
    try:
        raw = tomllib.loads(cfg.read_text())
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{cfg}: not valid TOML ({e})") from None
    unknown = set(raw) - _TOP_KEYS
    if unknown:
        raise ConfigError(f"{cfg}: unknown keys {sorted(unknown)}; allowed: {sorted(_TOP_KEYS)}")
    if "id" not in raw or "description" not in raw:
        raise ConfigError(f"{cfg}: needs 'id' and a [description] table")
    desc = raw["description"]
    extra = set(desc) - {"package", "path", "file", "package_dirs"}
    if extra:
        raise ConfigError(f"{cfg}: unknown keys in [description]: {sorted(extra)}")
    if "file" in desc:
        path = (cfg.parent / desc["file"]).resolve()
        package_dirs: tuple[Path, ...] = default_package_dirs(
            path, tuple((cfg.parent / d).resolve() for d in desc.get("package_dirs", [])))
    elif "package" in desc and "path" in desc:
        dist = desc["package"]
        if dist not in _PACKAGE_ROOTS:
            raise ConfigError(f"{cfg}: unknown description package '{dist}'; known: {sorted(_PACKAGE_ROOTS)}"
                              " (or use file = 'path/to/robot.urdf')")
        root, dirs = _PACKAGE_ROOTS[dist]
        base = _site_path(dist, root, cfg)
        path = base / desc["path"]
        package_dirs = tuple(_site_path(dist, d, cfg) for d in dirs)
    else:
        raise ConfigError(f"{cfg}: [description] needs either 'file' or both 'package' and 'path'")
    if not path.is_file():
        raise ConfigError(f"{cfg}: robot description {path} does not exist")
    frame = raw.get("frame", {})
    if set(frame) - {"up", "forward"}:
        raise ConfigError(f"{cfg}: unknown keys in [frame]: {sorted(set(frame) - {'up', 'forward'})}")
    up, forward = frame.get("up", "z"), frame.get("forward", "x")
    for axis in (up, forward):
        if axis not in _AXES:
            raise ConfigError(f"{cfg}: frame axis '{axis}' must be one of {_AXES}")
    if up.strip("-") == forward.strip("-"):
        raise ConfigError(f"{cfg}: frame.up and frame.forward must be different axes")
    sc = raw.get("self_collision", {})
    if set(sc) - {"exclude"}:
        raise ConfigError(f"{cfg}: unknown keys in [self_collision]: {sorted(set(sc) - {'exclude'})}")
    exclude = tuple(tuple(p) for p in sc.get("exclude", []))
    if any(len(p) != 2 for p in exclude):
        raise ConfigError(f"{cfg}: self_collision.exclude must be a list of [link_a, link_b] pairs")
    tpose = {k: float(v) for k, v in raw.get("tpose", {}).items()}
    return RobotSpec(
        id=str(raw["id"]), name=str(raw.get("name", raw["id"])), description=path,
        package_dirs=package_dirs, up=up, forward=forward, tpose=tpose,
        joint_limits=_parse_limits(raw.get("joint_limits", {}), cfg),
        collision_exclude=exclude, config_path=cfg,
    )


def list_ids() -> list[str]:
    """Registry ids, sorted (one per ``robots/*.toml``)."""
    return sorted(p.stem for p in robots_dir().glob("*.toml"))


def resolve(robot: str | os.PathLike) -> RobotSpec:
    """A registry id, a registry TOML path, or a path to any URDF/MJCF file -> :class:`RobotSpec`."""
    s = str(robot)
    p = Path(s)
    if p.suffix.lower() == ".toml":
        if not p.is_file():
            raise RobotNotFoundError(f"robot config {p} does not exist")
        return load_spec(p)
    if p.suffix.lower() in (".urdf", ".xml"):
        if not p.is_file():
            raise RobotNotFoundError(f"robot description {p} does not exist")
        p = p.resolve()
        return RobotSpec(id=p.stem, name=p.stem, description=p, package_dirs=default_package_dirs(p))
    cfg = robots_dir() / f"{s}.toml"
    if not cfg.is_file():
        known = ", ".join(list_ids()) or "(none)"
        raise RobotNotFoundError(f"unknown robot '{s}': not a registry id ({known}) and not a .urdf/.xml/.toml path")
    return load_spec(cfg)
