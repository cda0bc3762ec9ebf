"""Cheap copies of a parsed MJCF tree, and the check that two compiled models are the same.

Building a team parses the vehicle file once per process (:mod:`mjquad.physics.vehicle_file`)
and gives every entity its own copy of that tree. Parsing `os4.xml` with dm_control.mjcf costs
about 14 ms per vehicle, most of it in the default classes: each ``<default>`` carries one
element per defaultable tag (about 20), each with all its attributes, and a copy
(``copy.deepcopy``) rebuilds them all just the same. Two steps make a copy cheap:

* :func:`flatten_defaults` writes every element's class defaults out as its own attributes and
  removes the named default classes (the tree shrinks from ~210 elements to ~75);
* :func:`parseable_xml` writes the flattened tree once as XML that ``mjcf.from_xml_string``
  parses back, which is then each entity's copy (about 3.4 ms, against 4.8 ms for
  ``copy.deepcopy`` of the flattened tree).

Neither may change the compiled model: :func:`model_differences` compares every numeric array,
size, name and option of two ``mujoco.MjModel`` objects, and the vehicle module applies each
step only after checking it, once per file, against the plain tree (falling back otherwise).
"""

from __future__ import annotations

import contextlib
import gc
from collections.abc import Iterator
from xml.etree import ElementTree

import mujoco
import numpy as np
from dm_control import mjcf


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Pauses Python's cyclic garbage collector while a large tree is built.

    A world of 1000 vehicles creates about a million small MJCF objects, all of which stay
    alive: the collector's passes over them while they are made, and the passes of the young
    generations over them afterwards, find nothing and cost a fifth of the build. So the
    collector is off inside the block, and on leaving it every object alive is moved straight
    to the oldest generation (``gc.freeze()`` then ``gc.unfreeze()``), which only a full
    collection visits. Reference counting frees everything as usual throughout, and cyclic
    garbage is still collected, at the next full collection.
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        gc.freeze()
        gc.unfreeze()
        if enabled:
            gc.enable()


# -------------------------------------------------------------------------- defaults


def _class_of(element: mjcf.Element) -> mjcf.Element:
    """The default class that applies to `element` (MuJoCo's rule: its own ``class``, else the
    ``childclass`` of the nearest enclosing body or frame, else the model's main class)."""
    own = element.get_attributes().get("dclass")
    if own is not None:
        return own
    parent = element.parent
    while parent is not None and parent.tag in ("body", "frame"):
        childclass = parent.get_attributes().get("childclass")
        if childclass is not None:
            return childclass
        parent = parent.parent
    return element.root.default


def _default_chain(dclass: mjcf.Element) -> list[mjcf.Element]:
    """The default classes from the main one down to `dclass` (inner ones override)."""
    chain = []
    while dclass is not None and dclass.tag == "default":
        chain.append(dclass)
        dclass = dclass.parent
    return chain[::-1]


def _defaultable(root: mjcf.RootElement) -> list[mjcf.Element]:
    """Every element outside ``<default>`` whose schema has a ``class`` attribute."""
    out = []
    stack = [c for c in root.all_children() if c.tag != "default"]
    while stack:
        element = stack.pop()
        if "class" in element.spec.attributes:
            out.append(element)
        stack.extend(element.all_children())
    return out


def flatten_defaults(root: mjcf.RootElement) -> None:
    """Writes the class defaults of every element out as its own attributes (in place) and
    removes the named default classes and every ``childclass``.

    An element keeps the attributes it sets itself; the others come from its class chain with
    the same tag (the main class first, inner classes overriding). Defaults that MuJoCo applies
    across tags (an actuator default used by another actuator type, for example) are not
    carried over, so the caller must compare the compiled models (:func:`model_differences`).
    """
    for element in _defaultable(root):
        merged: dict = {}
        for dclass in _default_chain(_class_of(element)):
            child = getattr(dclass, element.tag, None)
            if child is not None:
                merged.update(child.get_attributes())
        own = element.get_attributes()
        merged.update({k: v for k, v in own.items() if k not in ("class", "dclass")})
        if "dclass" in own:
            element.dclass = None
        if merged:
            element.set_attributes(**merged)
    stack = list(root.all_children())
    while stack:
        element = stack.pop()
        if element.tag in ("body", "frame") and element.get_attributes().get("childclass"):
            element.childclass = None
        stack.extend(element.all_children())
    for dclass in list(root.default.all_children()):
        if dclass.tag == "default":
            dclass.remove()


# ------------------------------------------------------------------------------ copy


def parseable_xml(root: mjcf.RootElement) -> str:
    """The model's XML in the form ``mjcf.from_xml_string`` parses back into the same tree.

    ``to_xml_string`` writes for MuJoCo: the main default class as a nested class named
    ``"/"``, and ``class="/"`` on every element, which dm_control's own parser rejects (``/``
    is its scope separator). Here the main class's defaults move up to the top ``<default>``
    and the ``class="/"`` attributes go (the main class applies without them).
    """
    tree = ElementTree.fromstring(root.to_xml_string())
    top = tree.find("default")
    if top is not None:
        for main in [d for d in top.findall("default") if d.get("class") == "/"]:
            at = list(top).index(main)
            top.remove(main)
            for k, child in enumerate(list(main)):
                top.insert(at + k, child)
    for element in tree.iter():
        if element.get("class") == "/":
            del element.attrib["class"]
    return ElementTree.tostring(tree, encoding="unicode")


# ------------------------------------------------------------------------ comparison


def _struct_differences(a, b, prefix: str, out: list[str]) -> None:
    for name in dir(a):
        if name.startswith("_"):
            continue
        va, vb = getattr(a, name), getattr(b, name)
        if callable(va):
            continue
        key = f"{prefix}{name}"
        if isinstance(va, np.ndarray):
            if va.shape != vb.shape or not np.array_equal(va, vb, equal_nan=va.dtype.kind == "f"):
                out.append(key)
        elif isinstance(va, (bool, int, float, str, bytes)):
            if va != vb:
                out.append(key)
        elif hasattr(va, "__dict__") or type(va).__module__.startswith("mujoco"):
            _struct_differences(va, vb, key + ".", out)


def model_differences(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    """Names of the fields in which two compiled models differ (exact comparison): every
    array, size, name buffer, and the option, visual and statistic structs. Empty if the same."""
    out: list[str] = []
    _struct_differences(a, b, "", out)
    return out
