"""Rerun recordings of the planning scenarios: one ``.rrd`` per scenario.

Entities (mm, chest-plate frame, z up; ``time`` timeline in s), all under
``plan/<scenario>/`` (the run's recordings share one recording id, so each
scenario file keeps to its own root):

* ``world/obstacles``: the spheres (static ``Ellipsoids3D``, translucent red);
* ``world/<variant>/arm``: the dummy-human arm (shoulder-elbow-wrist-hand line
  strip) animated along each planned motion, ``world/<variant>/joints`` its
  joint centres, ``world/<variant>/hand_path`` the swept hand path (static
  line strip); ``<variant>`` is ``penalty``, ``exact`` and ``free`` (the free
  motion without avoidance, in grey);
* ``angles/<variant>/q1..q7`` (rad) and ``speeds/<variant>/q1..q7`` (rad/s).

The default blueprint opens on the 3D view beside the angle and speed plots
of the first planned variant.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.motion.trajectory import Trajectory
from pipeline.core.runs.rrlog import APPLICATION_ID, log_point_series, log_scalar_series, log_skeleton_series, recording
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.plan.experiment import ScenarioOutcome

COLORS = {"penalty": (230, 160, 60), "exact": (60, 160, 230), "free": (150, 150, 150)}


def blueprint(root: str, main_variant: str) -> rrb.Blueprint:
    """The 3D view of ``root`` beside the angle and speed plots of ``main_variant``."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin=f"{root}/world", name="arm and obstacles"),
            rrb.Vertical(
                rrb.TimeSeriesView(origin=f"{root}/angles/{main_variant}",
                                   name=f"joint angles ({main_variant}, rad)"),
                rrb.TimeSeriesView(origin=f"{root}/speeds/{main_variant}",
                                   name=f"joint speeds ({main_variant}, rad/s)"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


def write_scenario_recording(path: Path, outcome: ScenarioOutcome, geometry: ArmGeometry, t: FloatArray) -> Path:
    """Write the recording of one scenario, its motions sampled at times ``t`` (s, shape (n,)).

    ``outcome`` has a free motion (the stage records only those scenarios).
    """
    assert outcome.free is not None
    planned = [(v.variant, v.trajectory) for v in outcome.variants if v.trajectory is not None]
    trajs: list[tuple[str, Trajectory]] = [*planned, ("free", outcome.free)]
    main = planned[0][0] if planned else "free"
    root = f"plan/{outcome.key}"
    with recording(path, APPLICATION_ID, blueprint(root, main)) as rec:
        if outcome.spheres_mm.shape[0]:
            s = outcome.spheres_mm
            rec.log(f"{root}/world/obstacles", rr.Ellipsoids3D(
                centers=s[:, :3], half_sizes=np.repeat(s[:, 3:4], 3, axis=1), colors=[(220, 60, 60, 90)],
                fill_mode="solid", labels=[f"obstacle {i + 1}" for i in range(s.shape[0])]), static=True)
        for name, traj in trajs:
            q = traj.positions(t)
            pts = forward_kinematics(q, geometry).points_mm
            color = COLORS.get(name, (200, 200, 200))
            log_skeleton_series(rec, f"{root}/world/{name}/arm", t, pts, radius_mm=6.0, color=color)
            log_point_series(rec, f"{root}/world/{name}/joints", t, pts, radius_mm=10.0, color=color)
            rec.log(f"{root}/world/{name}/hand_path", rr.LineStrips3D([pts[:, 3]], radii=[2.0], colors=[color]),
                    static=True)
            log_scalar_series(rec, f"{root}/angles/{name}", t, q, JOINT_COLUMNS)
            log_scalar_series(rec, f"{root}/speeds/{name}", t, traj.speeds(t), JOINT_COLUMNS)
    return path
