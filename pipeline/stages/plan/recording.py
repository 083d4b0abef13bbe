"""Rerun recordings of the planning scenarios: one ``.rrd`` per scenario.

Entities (mm, chest-plate frame, z up; ``time`` timeline in s), all under
``plan/<scenario>/`` (the run's recordings share one recording id, so each
scenario file keeps to its own root):

* ``world/obstacles``: the spheres (static ``Ellipsoids3D``, translucent red),
  each labelled with whether it touches the free path;
* ``world/<variant>/arm``: the dummy-human arm (shoulder-elbow-wrist-hand line
  strip, labelled with the variant) animated along each planned motion,
  ``world/<variant>/joints`` its joint centres, ``world/<variant>/hand_path``
  the swept hand path (static line strip); ``<variant>`` is ``penalty``,
  ``exact`` and ``free`` (the free motion without avoidance);
* ``angles/<variant>/q1..q7`` (rad) and ``speeds/<variant>/q1..q7`` (rad/s),
  each joint in its one colour (:data:`pipeline.core.runs.rrlog.JOINT_COLORS`);
* ``obstacle/clearance_free_mm/obstacle_<i>``: the free arm's clearance from
  obstacle ``i`` along the motion (mm; distance from the sphere's surface to
  the nearest arm segment, negative inside it);
* ``obstacle/statement``: a text document saying whether the obstacles touch
  the free path (and so whether the variants had anything to avoid), with
  the minimum clearances and each variant's colour.

Every variant has one colour (:data:`pipeline.core.runs.rrlog.METHOD_COLORS`)
in the 3D view and the legend. The default blueprint (:func:`blueprint`): the
3D view (``arm and obstacles (mm)``) framing every arm and obstacle, the
statement (``scenario``), and the plots ``joint angles (<variant>, rad)``,
``joint speeds (<variant>, rad/s)`` of the first planned variant and
``free-path clearance (mm)``; the time panel plays the motion in a loop.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.motion.trajectory import Trajectory
from pipeline.core.runs.rrlog import (
    APPLICATION_ID,
    eye_controls,
    legend_markdown,
    log_point_series,
    log_scalar_series,
    log_skeleton_series,
    method_color,
    recording,
    time_panel,
)
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.experiment import ScenarioOutcome
from pipeline.stages.plan.obstacles import segment_distances

#: Titles of the 3D view, the statement and the clearance plot in the default blueprint.
SCENE_PANEL = "arm and obstacles (mm)"
STATEMENT_PANEL = "scenario"
CLEARANCE_PANEL = "free-path clearance (mm)"


def angles_panel(variant: str) -> str:
    """Title of the joint-angle plot of ``variant``."""
    return f"joint angles ({variant}, rad)"


def speeds_panel(variant: str) -> str:
    """Title of the joint-speed plot of ``variant``."""
    return f"joint speeds ({variant}, rad/s)"


def blueprint(root: str, main_variant: str, scene_mm: FloatArray | None = None,
              span_s: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The 3D view of ``root`` and the statement beside the angle and speed plots of ``main_variant``.

    ``scene_mm`` (points, (..., 3)) is what the camera frames; ``span_s`` the
    motion's times, played in a loop.
    """
    scene = rrb.Spatial3DView(origin=f"{root}/world", name=SCENE_PANEL,
                              eye_controls=eye_controls(scene_mm) if scene_mm is not None else None)
    parts: list = [rrb.Horizontal(
        rrb.Vertical(scene, rrb.TextDocumentView(origin=f"{root}/obstacle/statement", name=STATEMENT_PANEL),
                     row_shares=[3, 1]),
        rrb.Vertical(
            rrb.TimeSeriesView(origin=f"{root}/angles/{main_variant}", name=angles_panel(main_variant)),
            rrb.TimeSeriesView(origin=f"{root}/speeds/{main_variant}", name=speeds_panel(main_variant)),
            rrb.TimeSeriesView(origin=f"{root}/obstacle/clearance_free_mm", name=CLEARANCE_PANEL),
        ),
        column_shares=[3, 2],
    )]
    if span_s is not None:
        parts.append(time_panel(*span_s))
    return rrb.Blueprint(*parts, collapse_panels=True)


def free_clearance_mm(free_points_mm: FloatArray, spheres_mm: FloatArray) -> FloatArray:
    """The free arm's clearance from each sphere at every sample, shape (N, m), mm.

    Distance from the sphere's centre to the nearest of the arm's three
    segments, less its radius: negative where the arm passes through it.

    Parameters
    ----------
    free_points_mm : array, shape (m, 4, 3)
        Shoulder, elbow, wrist and hand of the free motion.
    spheres_mm : array, shape (N, 4)
        Centres and radii.
    """
    spheres_mm = np.asarray(spheres_mm, dtype=float).reshape(-1, 4)
    if not spheres_mm.shape[0]:
        return np.zeros((0, len(free_points_mm)))
    d = segment_distances(free_points_mm, spheres_mm[:, :3]).distance_mm.min(axis=2)
    return d - spheres_mm[:, 3:4]


def obstacle_statement(clearance_mm: FloatArray, variants: list[str]) -> str:
    """What the scenario shows, in Markdown: whether any obstacle touches the free path, and the colours.

    ``clearance_mm`` is :func:`free_clearance_mm`'s (N, m).
    """
    n = clearance_mm.shape[0]
    if n == 0:
        head = "**No obstacle**: every variant is the free motion."
        lines = []
    else:
        lowest = clearance_mm.min(axis=1)
        touching = [i for i in range(n) if lowest[i] < 0]
        if touching:
            head = (f"**The obstacle touches the free path** ({len(touching)} of {n}): the free arm (grey) passes "
                    "through it, and the planned variants have to go around it.")
        else:
            head = (f"**The obstacle does not touch the free path** (nearest {lowest.min():.0f} mm away): "
                    "the free motion is not in its way, so the variants have nothing to avoid.")
        lines = [f"- obstacle {i + 1}: minimum clearance of the free arm {lowest[i]:.0f} mm"
                 + (" (touches)" if lowest[i] < 0 else "") for i in range(n)]
    colors = legend_markdown("Variants", {v: method_color(v) for v in variants})
    return "\n".join([head, "", *lines, "", colors])


def write_scenario_recording(path: Path, outcome: ScenarioOutcome, geometry: ArmGeometry, t: FloatArray) -> Path:
    """Write the recording of one scenario, its motions sampled at times ``t`` (s, shape (n,)).

    ``outcome`` has a free motion (the stage records only those scenarios).
    """
    assert outcome.free is not None
    planned = [(v.variant, v.trajectory) for v in outcome.variants if v.trajectory is not None]
    trajs: list[tuple[str, Trajectory]] = [*planned, ("free", outcome.free)]
    main = planned[0][0] if planned else "free"
    root = f"plan/{outcome.key}"
    motions = [(name, traj, traj.positions(t)) for name, traj in trajs]
    points = {name: forward_kinematics(q, geometry).points_mm for name, _, q in motions}
    spheres = np.asarray(outcome.spheres_mm, dtype=float).reshape(-1, 4)
    clearance = free_clearance_mm(points["free"], spheres)
    scene = [p.reshape(-1, 3) for p in points.values()]
    scene += [(spheres[:, None, :3] + sign * spheres[:, None, 3:4] * np.eye(3)).reshape(-1, 3) for sign in (-1, 1)]
    span = (float(t[0]), float(t[-1])) if len(t) else None
    with recording(path, APPLICATION_ID, blueprint(root, main, np.concatenate(scene), span)) as rec:
        if spheres.shape[0]:
            touches = clearance.min(axis=1) < 0
            rec.log(f"{root}/world/obstacles", rr.Ellipsoids3D(
                centers=spheres[:, :3], half_sizes=np.repeat(spheres[:, 3:4], 3, axis=1), colors=[(220, 60, 60, 90)],
                fill_mode="solid", labels=[f"obstacle {i + 1}: " + ("touches the free path" if hit else "clear of it")
                                           for i, hit in enumerate(touches)]), static=True)
        rec.log(f"{root}/obstacle/statement", rr.TextDocument(obstacle_statement(clearance, [n for n, _ in trajs]),
                                                              media_type=rr.MediaType.MARKDOWN), static=True)
        if spheres.shape[0]:
            log_scalar_series(rec, f"{root}/obstacle/clearance_free_mm", t, clearance.T,
                              [f"obstacle_{i + 1}" for i in range(spheres.shape[0])])
        for name, traj, q in motions:
            pts = points[name]
            color = method_color(name)
            log_skeleton_series(rec, f"{root}/world/{name}/arm", t, pts, radius_mm=6.0, color=color, label=name)
            log_point_series(rec, f"{root}/world/{name}/joints", t, pts, radius_mm=10.0, color=color)
            rec.log(f"{root}/world/{name}/hand_path", rr.LineStrips3D([pts[:, 3]], radii=[2.0], colors=[color]),
                    static=True)
            log_scalar_series(rec, f"{root}/angles/{name}", t, q, JOINT_COLUMNS)
            log_scalar_series(rec, f"{root}/speeds/{name}", t, traj.speeds(t), JOINT_COLUMNS)
    return path
