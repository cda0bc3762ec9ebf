"""The vehicle file, parsed and processed once per process and copied for each entity.

:class:`~mjquad.physics.vehicle.Quadrotor` needs the file's tree with the base body flattened
into the attachment frame (:func:`processed_tree`). Parsing it is most of the cost of an
entity (about 14 ms with dm_control.mjcf), so a team parses it once per process and file
version (:func:`template`) and gives each entity its own copy (:mod:`mjquad.physics.mjcf_tree`),
after checking that the copy compiles to the same model.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from mjquad.physics import mjcf_tree


def processed_tree(path: str, visual_geoms: bool) -> tuple[mjcf.RootElement, dict]:
    """The vehicle file parsed, its base body flattened into the world body (see
    :meth:`mjquad.physics.vehicle.Quadrotor._build`), and the base body's inertial
    attributes (the plain path; teams copy :func:`template` instead)."""
    path = Path(path)
    root = mjcf.from_path(str(path))
    base = root.find("body", "base")
    if base is None:
        raise ValueError(f"{path}: the vehicle's root body must be named 'base'")
    joints = base.find_all("joint")
    if len(joints) != 1 or joints[0].tag != "freejoint":
        raise ValueError(f"{path}: the vehicle must have exactly one joint, a freejoint")
    for attr in ("pos", "quat", "euler", "axisangle", "xyaxes", "zaxis"):
        v = getattr(base, attr)
        if v is not None and not np.allclose(v, [0, 0, 0] if attr != "quat" else [1, 0, 0, 0]):
            raise ValueError(f"{path}: body 'base' must have no {attr} (got {list(v)})")
    if base.find_all("body"):
        raise ValueError(f"{path}: body 'base' must have no child bodies")
    if base.inertial is None:
        raise ValueError(f"{path}: body 'base' needs an explicit <inertial>")
    inertial = base.inertial.get_attributes()
    childclass = base.childclass
    referrers = [
        (el, el.site.name) for el in root.find_all("actuator") + root.find_all("sensor")
        if getattr(el, "site", None) is not None
    ]
    moved: dict[str, mjcf.Element] = {}
    for child in list(base.all_children()):
        if child.tag in ("inertial", "freejoint", "joint"):
            continue
        attrs = child.get_attributes()
        child_name = child.name
        child.remove()
        if "dclass" not in attrs and childclass is not None:
            attrs["dclass"] = childclass
        dclass = attrs.get("dclass")
        if child.tag == "geom" and not visual_geoms and dclass is not None \
                and dclass.dclass == "visual":
            continue
        moved[child_name] = root.worldbody.add(child.tag, **attrs)
    base.remove()
    for element, site_name in referrers:
        element.site = moved[site_name]
    for key in root.find_all("key"):
        key.remove()
    return root, inertial


@dataclass(frozen=True)
class VehicleTemplate:
    """A processed vehicle tree that is never attached itself, only copied.

    Attributes:
        root: The processed tree (flattened defaults when that compiles the same).
        inertial: The base body's inertial attributes.
        copier: Makes a copy of ``root``: parses the tree's XML
            (:func:`~mjquad.physics.mjcf_tree.parseable_xml`) once written, or
            ``copy.deepcopy`` if that did not reproduce the tree.
        flattened: Whether the defaults were flattened.
    """

    root: mjcf.RootElement
    inertial: dict
    copier: Callable[[], mjcf.RootElement]
    flattened: bool

    def copy(self) -> mjcf.RootElement:
        """A fresh, independent copy of the tree."""
        return self.copier()


@functools.lru_cache(maxsize=16)
def template(path: str, mtime_ns: int, visual_geoms: bool) -> VehicleTemplate:
    """The vehicle file parsed and processed once per process (and file version).

    Each step of the fast path is checked here against the plain tree, once: the flattened
    defaults must compile to the same model (every array, name and option equal), and a copy
    parsed from the written XML must write the same XML as the tree itself; otherwise the
    slower, equivalent step is used.
    """
    root, inertial = processed_tree(path, visual_geoms)
    plain = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    flat, _ = processed_tree(path, visual_geoms)
    try:
        mjcf_tree.flatten_defaults(flat)
        model = mujoco.MjModel.from_xml_string(flat.to_xml_string(), flat.get_assets())
        flattened = not mjcf_tree.model_differences(plain, model)
    except (AttributeError, ValueError):
        flattened = False
    if flattened:
        root = flat
    copier: Callable[[], mjcf.RootElement] = functools.partial(copy.deepcopy, root)
    if not root.get_assets():  # asset files would need the file's own paths: keep deepcopy
        try:
            parse = functools.partial(mjcf.from_xml_string, mjcf_tree.parseable_xml(root),
                                      model_dir=str(Path(path).parent))
            if parse().to_xml_string() == root.to_xml_string():
                copier = parse
        except (AttributeError, ValueError):
            pass
    return VehicleTemplate(root=root, inertial=dict(inertial), copier=copier, flattened=flattened)


@functools.lru_cache(maxsize=16)
def site_frames(path: str, mtime_ns: int) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Body-frame position (3,) and orientation (3, 3) of every site of the standalone model."""
    model = mujoco.MjModel.from_xml_path(path)
    frames = {}
    for i in range(model.nsite):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, model.site_quat[i])
        frames[model.site(i).name] = (model.site_pos[i].copy(), R.reshape(3, 3))
    return frames
