"""The ground-truth human-robot distance (the d of (10.2) measured without the camera).

:class:`HumanRobotDistance` samples the analytic distance from the robot's surface points (the
digital twin of :class:`~dnnism_drake.vision.perception.RobotTwinCloud`, posed at the TRUE q)
to the posed primitives of :class:`~dnnism_drake.hri.human.HumanBody` (its ``primitives``
output), with :func:`~dnnism_drake.hri.human_math.distance_to_body`. It is what a safety claim
is checked against (spec-ch10 P5: one camera does not see the far side of the human, so the
perceived Λ over-estimates the distance).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from dnnism_drake.errors import check_positive
from dnnism_drake.hri import human_math

__all__ = ["HumanRobotDistance", "robot_human_distance"]


def robot_human_distance(robot_points, world_primitives, link_ids=None) -> tuple[float, np.ndarray, int]:
    """``(d, p_robot, link)``: the minimum signed distance from the robot points to the body
    (negative = penetration), the robot point that attains it and its link label (-1 without
    labels); ``(inf, nan, -1)`` without points or primitives."""
    P = np.atleast_2d(np.asarray(robot_points, dtype=float))
    if P.size == 0 or not world_primitives:
        return float("inf"), np.full(3, np.nan), -1
    d = human_math.distance_to_body(P, world_primitives)
    i = int(np.argmin(d))
    link = -1 if link_ids is None else int(np.asarray(link_ids)[i])
    return float(d[i]), P[i].copy(), link


class HumanRobotDistance(LeafSystem):
    """Samples the ground-truth robot-to-human distance every ``period`` s.

    .. pydrake_system::

        name: HumanRobotDistance
        input_ports:
        - robot_cloud
        - primitives
        output_ports:
        - distance
        - robot_point
        - link_index

    * ``robot_cloud``: abstract :class:`~dnnism_drake.vision.perception_math.RobotCloud` (points
      in the world = base frame, with link labels), e.g. a ``RobotTwinCloud`` fed by the TRUE
      plant state at the same period.
    * ``primitives``: the ``HumanBody.primitives`` output (list of (Primitive, X_WG)).
    * ``distance`` (1): the minimum over the robot points (links in ``exclude_links`` left
      out; link 0 by default: it is fixed to the floor, spec P7); ``robot_point`` (3);
      ``link_index`` (1). All from state (updated at the period, offset ``offset``).
    """

    def __init__(self, *, period: float, offset: float = 0.0, exclude_links=(0,)):
        super().__init__()
        from dnnism_drake.vision.perception_math import RobotCloud

        self._period = check_positive("HumanRobotDistance", "period", period)
        self._exclude = np.asarray(list(exclude_links), dtype=int)
        self._cloud = self.DeclareAbstractInputPort("robot_cloud", AbstractValue.Make(RobotCloud.empty()))
        self._prims = self.DeclareAbstractInputPort("primitives", AbstractValue.Make([]))
        self._xd = self.DeclareDiscreteState(np.r_[np.inf, np.full(3, np.nan), -1.0])
        deps = {self.xd_ticket()}
        self.DeclareVectorOutputPort("distance", 1, lambda c, o: o.SetAtIndex(0, self._s(c)[0]),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("robot_point", 3, lambda c, o: o.SetFromVector(self._s(c)[1:4]),
                                     prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("link_index", 1, lambda c, o: o.SetAtIndex(0, self._s(c)[4]),
                                     prerequisites_of_calc=deps)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, check_positive(
            "HumanRobotDistance", "offset", offset, allow_zero=True), self._update)

    def _s(self, context):
        return context.get_discrete_state(self._xd).get_value()

    def _update(self, context, discrete_state):
        cloud = self._cloud.Eval(context)
        keep = ~np.isin(cloud.labels, self._exclude) if self._exclude.size else slice(None)
        d, p, link = robot_human_distance(cloud.points[keep], self._prims.Eval(context), cloud.labels[keep])
        discrete_state.get_mutable_vector(self._xd).SetFromVector(np.r_[d, p, float(link)])
