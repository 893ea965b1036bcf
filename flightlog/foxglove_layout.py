"""The Foxglove layout for our topics: one file that shows a log or the live swarm.

Built with the typed layout classes of the official ``foxglove-sdk``
(``foxglove.layouts``) rather than a hand-written JSON blob, so a renamed
or retyped setting fails here, at build time, not silently in the app. The
topics come from :mod:`flightlog.recorder` and the frames from
:mod:`flightlog.foxglove`, the same names the recorder and the live server
use, so the one layout serves ``swarm log`` files and ``--foxglove`` alike.

What it shows (left to right, top to bottom):

- a 3D panel on the mission frame (``world``, ENU): ``/swarm/scene``
  (vehicles, command arrows, neighbour links, obstacles, goal), the poses of
  ``/swarm/poses`` as arrows, and the ``/tf`` frames ``vehicle_<sysid>``
  with their names; a 10 m grid for scale;
- three plots of ``/swarm/metrics``: distance to the goal; minimum
  separation and formation error; total potential;
- a Map panel: every ``foxglove.LocationFix`` topic (``/vehicles/<sysid>/fix``)
  is drawn unless it is ticked off, so no vehicle ids are needed here;
- a Log panel on ``/events``;
- a Raw Messages panel on ``/swarm/mission`` (what was flown).

Pure: building the layout reads nothing and writes nothing; the CLI
(``swarm log layout``) writes the file.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from flightlog.foxglove import WORLD
from flightlog.recorder import (
    TOPIC_EVENTS,
    TOPIC_METRICS,
    TOPIC_MISSION,
    TOPIC_POSES,
    TOPIC_SCENE,
)

GRID_SIZE_M = 200.0
"""Side of the 3D panel's ground grid, m (the paper's cases fit in it)."""
GRID_CELL_M = 10.0
"""One grid square, m: the scale an operator reads distances by."""
CAMERA_DISTANCE_M = 150.0
"""How far the 3D camera starts from the origin of ``world``, m (the app's default is 20)."""


def _metric(field: str) -> str:
    """The message path of one top-level field of /swarm/metrics."""
    return f"{TOPIC_METRICS}.{field}"


def _plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
    """A time plot of (field, legend label) pairs of /swarm/metrics."""
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=_metric(f), label=label) for f, label in series],
            show_legend=True,
            legend_display="floating",
            x_axis_val="timestamp",
        ),
    )


def _three_dee() -> fl.ThreeDeePanel:
    """The mission frame in 3D: scene, poses and frames, the camera on ``world``."""
    return fl.ThreeDeePanel(
        title="Swarm (world, ENU)",
        config=fl.ThreeDeeConfig(
            follow_tf=WORLD,
            fixed_frame=WORLD,
            follow_mode="follow-none",
            enu_frame_id=WORLD,
            camera_state=fl.ThreeDeeCameraState(
                distance=CAMERA_DISTANCE_M, perspective=True, phi=50.0
            ),
            scene=fl.BaseRendererSceneSettings(
                transforms=fl.BaseRendererTransforms(visible=True, show_label=True, axis_size=2.0)
            ),
            topics={
                TOPIC_SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                TOPIC_POSES: fl.BaseRendererPosesTopicSettings(visible=True, type="arrow"),
            },
            layers={
                "grid": fl.BaseRendererGridLayerSettings(
                    instance_id="grid",
                    label="Grid (10 m)",
                    visible=True,
                    frame_id=WORLD,
                    size=GRID_SIZE_M,
                    divisions=GRID_SIZE_M / GRID_CELL_M,
                )
            },
        ),
    )


def swarm_layout() -> fl.Layout:
    """The layout of our topics (see the module docstring for what each panel shows)."""
    plots = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(content=_plot("Distance to goal (m)", ("distance_to_goal_m", "centre"))),
            fl.SplitItem(
                content=_plot(
                    "Separation and formation (m)",
                    ("min_separation_m", "min separation"),
                    ("formation_error_m", "formation error"),
                )
            ),
            fl.SplitItem(content=_plot("Total potential J", ("total_potential", "J"))),
        ],
    )
    left = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=_three_dee()),
            fl.SplitItem(proportion=1, content=plots),
        ],
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                proportion=3,
                content=fl.MapPanel(title="Vehicles on the map", config=fl.MapConfig()),
            ),
            fl.SplitItem(
                proportion=2,
                content=fl.LogPanel(
                    title="Events", config=fl.LogConfig(topic_to_render=TOPIC_EVENTS)
                ),
            ),
            fl.SplitItem(
                proportion=2,
                content=fl.RawMessagesPanel(
                    title="Mission", config=fl.RawMessagesConfig(topic_path=TOPIC_MISSION)
                ),
            ),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(proportion=3, content=left),
                fl.SplitItem(proportion=2, content=right),
            ],
        )
    )


def layout_json() -> str:
    """The layout as the file the Foxglove app imports: indented JSON, ending in a newline."""
    return json.dumps(json.loads(swarm_layout().to_json()), indent=2) + "\n"
