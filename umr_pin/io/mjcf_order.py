"""MuJoCo's joint order read from an MJCF file, without MuJoCo.

MuJoCo lays ``qpos`` out joint by joint in the order the joints appear in the document (a
depth-first walk of ``<worldbody>``, which is the document order of the ``<joint>`` elements).
Only hinge and slide joints are scalar: they are the ``qpos[7:]`` columns of a floating humanoid.
Free joints (``<freejoint/>`` or ``type="free"``) and ball joints are skipped.

A joint's type comes from its own ``type`` attribute, else from the ``<default>`` class that applies
to it (its ``class`` attribute, else the nearest enclosing body's ``childclass``, else ``main``),
walking up the nesting of default classes; MuJoCo's own default is ``hinge``.  ``<include file=.../>``
is resolved relative to the including file.

We parse with :mod:`xml.etree` rather than ``mujoco.MjModel.from_xml_path`` because MuJoCo is an
optional dependency and compiling a model (meshes included) only to list names is slow.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from pathlib import Path

from umr_pin.errors import InputError

#: Joint types that own exactly one ``qpos`` entry.
SCALAR_JOINT_TYPES = ("hinge", "slide")
_MUJOCO_DEFAULT_TYPE = "hinge"
_MAX_INCLUDE_DEPTH = 16


def _parse(path: Path) -> ET.Element:
    try:
        return ET.parse(path).getroot()
    except FileNotFoundError:
        raise InputError(f"{path}: MJCF file not found; expected the path of a MuJoCo XML model") from None
    except ET.ParseError as exc:
        raise InputError(f"{path}: not a well-formed MJCF (XML) file ({exc})") from None


def _expand_includes(elem: ET.Element, base: Path, depth: int = 0) -> None:
    """Replace every ``<include file=.../>`` below ``elem`` by the children of the included root, in place."""
    if depth > _MAX_INCLUDE_DEPTH:
        raise InputError(f"{base}: MJCF <include> nesting deeper than {_MAX_INCLUDE_DEPTH}; expected no include cycle")
    children = list(elem)
    for i, child in reversed(list(enumerate(children))):
        if child.tag == "include":
            file = child.get("file")
            if not file:
                raise InputError(f"{base}: an MJCF <include> has no 'file' attribute")
            inc_path = (base / file) if not os.path.isabs(file) else Path(file)
            inc_root = _parse(inc_path)
            _expand_includes(inc_root, inc_path.parent, depth + 1)
            elem.remove(child)
            for k, sub in enumerate(list(inc_root)):
                elem.insert(i + k, sub)
        else:
            _expand_includes(child, base, depth)


def _default_joint_types(root: ET.Element) -> dict[str, str | None]:
    """Joint type set by each default class (None when the class leaves it to its parent), parents resolved."""
    resolved: dict[str, str | None] = {}

    def walk(node: ET.Element, inherited: str | None) -> None:
        name = node.get("class", "main")
        own = next((j.get("type") for j in node.findall("joint") if j.get("type")), None)
        current = own if own is not None else inherited
        resolved[name] = current
        for sub in node.findall("default"):
            walk(sub, current)

    for top in root.findall("default"):
        walk(top, None)
    return resolved


def mjcf_joint_names(path: str | os.PathLike, types: tuple[str, ...] = SCALAR_JOINT_TYPES) -> tuple[str, ...]:
    """Names of the scalar (hinge/slide) joints of an MJCF in MuJoCo ``qpos`` order.

    Args:
        path: the MJCF file.
        types: joint types to keep (default hinge and slide).

    Returns:
        The joint names, in document order; for a floating humanoid these are the ``qpos[7:]`` columns.

    Raises:
        InputError: the file is missing or malformed, has no ``<worldbody>``, or a kept joint has no name.
    """
    path = Path(path)
    root = _parse(path)
    if root.tag != "mujoco":
        raise InputError(f"{path}: root element is <{root.tag}>; expected an MJCF file with a <mujoco> root")
    _expand_includes(root, path.parent)
    default_types = _default_joint_types(root)
    worldbodies = root.findall("worldbody")
    if not worldbodies:
        raise InputError(f"{path}: MJCF has no <worldbody>; expected a MuJoCo model with bodies and joints")

    names: list[str] = []

    def walk(body: ET.Element, childclass: str) -> None:
        for child in body:
            if child.tag == "joint":
                cls = child.get("class", childclass)
                jtype = child.get("type") or default_types.get(cls) or _MUJOCO_DEFAULT_TYPE
                if jtype in types:
                    name = child.get("name")
                    if not name:
                        raise InputError(f"{path}: an MJCF {jtype} joint has no name; joints are mapped by name")
                    names.append(name)
            elif child.tag in ("body", "frame"):  # MuJoCo 3 <frame> groups bodies and joints
                walk(child, child.get("childclass", childclass))

    for wb in worldbodies:
        walk(wb, wb.get("childclass", "main"))
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise InputError(f"{path}: MJCF joint names {dup} occur more than once; expected unique joint names")
    return tuple(names)
