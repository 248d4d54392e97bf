"""Static scene dressing for camera experiments: a floor the camera (and Meshcat) can see.

The floor is anchored SceneGraph geometry of its own source (so it can be added after the
MultibodyPlant is finalized) with illustration and perception roles and no proximity role
(a MultibodyPlant aborts on contact with geometry it does not own).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pydrake.geometry import (Box, GeometryInstance, MakePhongIllustrationProperties, PerceptionProperties,
                              RenderLabel, Rgba)
from pydrake.math import RigidTransform

from dnnism_drake.errors import ConfigError, as_vector, check_positive

#: Default RenderLabel of the floor (the plant uses body indices; the human 100).
FLOOR_LABEL = 200


@dataclasses.dataclass(frozen=True)
class FloorHandles:
    source_id: object
    geometry_id: object
    label: int
    top_z: float


def add_floor(scene_graph, *, size=(6.0, 6.0), thickness: float = 0.02, top_z: float = 0.0,
              rgba=(0.82, 0.82, 0.78, 1.0), label: int = FLOOR_LABEL, name: str = "floor") -> FloorHandles:
    """Registers a world-fixed floor slab whose top face is the plane ``z = top_z``.

    Args:
        scene_graph: the SceneGraph (before the diagram is built).
        size: ``(x, y)`` extent in m, centred at the world origin.
        thickness: slab thickness in m.
        top_z: height of the top face in m.
        rgba: colour.
        label: its RenderLabel (1..32763).
        name: source and geometry name.
    """
    sx, sy = (check_positive("add_floor", "size", v) for v in as_vector("add_floor", "size", size, size=2))
    th = check_positive("add_floor", "thickness", thickness)
    colour = as_vector("add_floor", "rgba", rgba, size=4)
    if not isinstance(label, int) or not (1 <= label < 32764):
        raise ConfigError(f"add_floor: label={label!r} must be an integer in [1, 32763]")
    source_id = scene_graph.RegisterSource(name)
    inst = GeometryInstance(RigidTransform([0.0, 0.0, float(top_z) - 0.5 * th]), Box(sx, sy, th), name)
    inst.set_illustration_properties(MakePhongIllustrationProperties(np.asarray(colour)))
    perception = PerceptionProperties()
    perception.AddProperty("phong", "diffuse", Rgba(*colour))
    perception.AddProperty("label", "id", RenderLabel(label))
    inst.set_perception_properties(perception)
    gid = scene_graph.RegisterAnchoredGeometry(source_id, inst)
    return FloorHandles(source_id=source_id, geometry_id=gid, label=label, top_z=float(top_z))
