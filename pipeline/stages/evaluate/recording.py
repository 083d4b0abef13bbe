"""``evaluate.rrd``: the human arm and the generated arms side by side, with their joint curves.

Entities (mm, the arm's base frame, z up; ``time`` timeline in s, the shown
trials laid end to end, each cleared when it ends):

* ``evaluate/<sNN/tNN/rN>/<method>/arm``: the arm (shoulder-elbow-wrist-hand
  line strip, forward kinematics with the subject's calibrated arm, labelled
  with the method) along the human segment (``human``) and each method's motion
  (per-task grouping and the baselines), each method at its own place
  ``SPACING_MM`` apart along x, human first, the same in every trial;
  ``.../<method>/hand_path`` the swept hand path;
* ``evaluate/<sNN/tNN/rN>/joints/<qN>/<method>``: the joint angle (rad), one
  series per method;
* ``evaluate/legend``: a text document naming each method's colour and place.

Every method has one colour (:data:`pipeline.core.runs.rrlog.METHOD_COLORS`)
in the 3D view, the plots and the legend. The default blueprint
(:func:`blueprint`) shows the 3D view framing every arm of every shown trial
(panel ``human and generated arms (mm)``), the legend (``methods``) and one
plot per joint (``q1 (rad)`` .. ``q7 (rad)``); its time panel plays the first
trial in a loop.

Everything is under ``evaluate/``, so the run's other recordings (one
recording id per run) never share an entity with it.

Trials: ``rerun.sample_size`` of them, one per task as far as they go.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from pipeline.config.evaluate import HUMAN
from pipeline.core.arm.chain import forward_kinematics
from pipeline.core.arm.geometry import ArmGeometry
from pipeline.core.runs.rrlog import (
    APPLICATION_ID,
    TIMELINE,
    eye_controls,
    legend_markdown,
    log_scalar_series,
    log_skeleton_series,
    method_color,
    recording,
    time_panel,
    trial_entity,
)
from pipeline.core.vocabulary.columns import JOINT_COLUMNS
from pipeline.core.vocabulary.types import FloatArray
from pipeline.stages.evaluate.figures import motions_by_trial, shown_trials

SPACING_MM = 700.0
#: Title of the 3D view and of the legend panel in the default blueprint.
SCENE_PANEL = "human and generated arms (mm)"
LEGEND_PANEL = "methods"
LEGEND_ENTITY = "evaluate/legend"
#: Pause (s) on the timeline between two shown trials.
GAP_S = 1.0


def joint_panel(joint: str) -> str:
    """Title of the plot of one joint's angle in the default blueprint, e.g. ``q3 (rad)``."""
    return f"{joint} (rad)"


def blueprint(trials: list[str], scene_mm: FloatArray | None, first_span_s: tuple[float, float] | None
              ) -> rrb.Blueprint:
    """The 3D view of every arm and the legend beside one plot per joint of every trial in ``trials``.

    ``trials`` are trial labels (``sNN/tNN/rN``); ``scene_mm`` the arm points
    the camera frames; ``first_span_s`` the first trial's times on the timeline.
    """
    scene = rrb.Spatial3DView(name=SCENE_PANEL, origin="evaluate",
                              eye_controls=eye_controls(scene_mm) if scene_mm is not None else None)
    legend = rrb.TextDocumentView(name=LEGEND_PANEL, origin=LEGEND_ENTITY)
    plots = [rrb.TimeSeriesView(name=joint_panel(q), origin="/",
                                contents=[f"+ /evaluate/{t}/joints/{q}/**" for t in trials])
             for q in JOINT_COLUMNS]
    parts: list = [rrb.Horizontal(rrb.Vertical(scene, legend, row_shares=[5, 1]), rrb.Grid(*plots, grid_columns=2),
                                  column_shares=[3, 2])]
    if first_span_s is not None:
        parts.append(time_panel(*first_span_s))
    return rrb.Blueprint(*parts, collapse_panels=True)


def write_recording(path: Path, motions: list, geometries: dict[int, ArmGeometry], sample_size: int) -> Path:
    """Write the recording of ``sample_size`` trials from the sampled ``motions``.

    ``motions`` are ``(method, basis, key, time_s, q)`` tuples (``q`` of shape
    (n, 7), rad); ``geometries`` maps a subject to its calibrated arm.
    """
    by_trial = motions_by_trial(motions)
    trials = shown_trials([k for k, ms in by_trial.items() if k[0] in geometries and any(x[0] == HUMAN for x in ms)],
                          sample_size)
    # One place per method in every trial, the human first.
    methods = [HUMAN] + list(dict.fromkeys(m[0] for k in trials for m in by_trial[k] if m[0] != HUMAN))
    slot = {m: i for i, m in enumerate(methods)}
    arms = {key: [(method, np.asarray(t, dtype=float), q,
                   forward_kinematics(q, geometries[key[0]]).points_mm + np.array([slot[method] * SPACING_MM, 0, 0]))
                  for method, _, _, t, q in by_trial[key]] for key in trials}
    spans, offset = [], 0.0
    for key in trials:
        start = min(float(t[0]) for _, t, _, _ in arms[key])
        end = max(float(t[-1]) for _, t, _, _ in arms[key])
        spans.append((offset - start, offset, offset + end - start))  # (shift, first, last) on the timeline
        offset += end - start + GAP_S
    scene = np.concatenate([p.reshape(-1, 3) for key in trials for *_, p in arms[key]]) if trials else None
    labels = [trial_entity(*k) for k in trials]
    with recording(path, APPLICATION_ID, blueprint(labels, scene, spans[0][1:] if spans else None)) as rec:
        rec.log(LEGEND_ENTITY, rr.TextDocument(legend_markdown(
            "Methods (3D arms left to right, plot lines)", {m: method_color(m) for m in methods},
            {m: f"arm {i + 1} from the left (x = {i * SPACING_MM:.0f} mm)" for i, m in enumerate(methods)}),
            media_type=rr.MediaType.MARKDOWN), static=True)
        for key, label, (shift, first, last) in zip(trials, labels, spans, strict=True):
            root = f"evaluate/{label}"
            rec.set_time(TIMELINE, duration=first)
            for method, t, q, pts in arms[key]:
                color = method_color(method)
                log_skeleton_series(rec, f"{root}/{method}/arm", shift + t, pts, radius_mm=6.0, color=color,
                                    label=method)
                rec.set_time(TIMELINE, duration=first)
                rec.log(f"{root}/{method}/hand_path", rr.LineStrips3D([pts[:, 3]], radii=[2.0], colors=[color]))
                for j, joint in enumerate(JOINT_COLUMNS):
                    log_scalar_series(rec, f"{root}/joints/{joint}", shift + t, q[:, j : j + 1], [method], [color])
            rec.set_time(TIMELINE, duration=last + 0.5 * GAP_S)
            for method, *_ in arms[key]:
                rec.log(f"{root}/{method}", rr.Clear(recursive=True))
    return path
