"""Meshcat replays of closed loops, recorded without changing the simulation.

:func:`add_loop_replay` attaches a recorder (localhost Meshcat server, recording only, no
live updates) to a SceneGraph, with frames on controller sample times
(:func:`replay_frame_period`); :func:`save_loop_replay` writes the self-contained
``replay.html`` (opens offline in a browser) after :func:`~dnnism_drake.loops.simulate_loop`.
Both wrap :mod:`dnnism_drake.analysis.replay`.
"""

from __future__ import annotations

import math

from dnnism_drake.errors import check_positive

#: Initial viewpoint of the Panda loops' replays (world frame, m): the arm is at the origin;
#: this looks at its workspace from the front right, slightly above (q1* swings it about z).
REPLAY_CAMERA_POSITION = (1.3, -1.0, 0.9)
REPLAY_CAMERA_TARGET = (0.0, 0.0, 0.4)

__all__ = ["REPLAY_CAMERA_POSITION", "REPLAY_CAMERA_TARGET", "add_loop_replay", "replay_frame_period",
           "save_loop_replay"]


def replay_frame_period(replay_period: float, control_period: float) -> float:
    """``replay_period`` rounded up to a whole number (>= 1) of ``control_period`` (never a
    finer frame period than asked for).

    The recorder's publish events then fall on controller sample times, where the fixed-step
    integrator ends a step anyway; a period off that grid would make the simulator end a
    step at every frame and so change the trajectory.
    """
    Ts = check_positive("replay_frame_period", "control_period", control_period)
    P = check_positive("replay_frame_period", "replay_period", replay_period)
    return max(1, math.ceil(P / Ts - 1e-9)) * Ts


def add_loop_replay(builder, scene_graph, control_period: float, replay_period: float, *,
                    camera_position=REPLAY_CAMERA_POSITION, camera_target=REPLAY_CAMERA_TARGET):
    """Adds a Meshcat recorder on ``scene_graph`` (a SceneGraph, or plant handles with a
    ``scene_graph`` attribute such as :class:`~dnnism_drake.plants.panda.station.PandaHandles`;
    illustration role); returns its :class:`~dnnism_drake.analysis.replay.ReplayHandles`.
    Frames every :func:`replay_frame_period` (``replay_period``, ``control_period``) s."""
    from dnnism_drake.analysis.replay import add_replay_recorder

    sg = getattr(scene_graph, "scene_graph", scene_graph)
    return add_replay_recorder(builder, sg, publish_period=replay_frame_period(replay_period, control_period),
                               live=False, camera_position=camera_position, camera_target=camera_target)


def save_loop_replay(loop, path):
    """Writes the recording of ``loop``'s last simulation as a self-contained HTML file;
    returns the path (None if the loop was built without a replay). Call it after
    :func:`~dnnism_drake.loops.simulate_loop` (a run stopped early keeps the frames up to
    that time)."""
    from dnnism_drake.analysis.replay import save_replay

    if loop.replay is None:
        return None
    return save_replay(loop.replay, path)
