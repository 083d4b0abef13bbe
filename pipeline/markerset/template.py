"""A marker-set file's skeleton from one recording's labels, with guesses where the labels follow a known protocol.

:func:`guess_roles` reads the labels against common protocols: the ISB
thorax and landmarks (Wu et al. 2005: IJ, PX, C7, T8, the acromion, the
epicondyles, the styloids, the metacarpal heads), Vicon Plug-in Gait's upper
body (CLAV, STRN, C7, T10, RSHO, RUPA, RELB, RFRA, RWRA, RWRB, RFIN) and
numbered skin-marker clusters in the UE-ADL style (RUAR1..4, RLAR1..4,
RHAN1..4, acromion clusters RSHO1..4 and LSHO1..4, a sternum marker and the
landmarks RGTH, RLEP, RMEP, RSPR, RSPU). :func:`template_text` writes every
key of the schema (:mod:`pipeline.core.markers.markerset`) with a comment
saying what to fill in, a guess where there is one (each marked ``GUESS``)
and ``~`` (empty, which the loader refuses naming the key) where there is
none, and lists the recording's labels. The arm side is the one whose labels
(``R``/``L`` prefix) the recording has more of, right on a tie.
"""

from __future__ import annotations

import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.core.markers.lab_axes import AXES, DEFAULT_UP
from pipeline.core.markers.markerset import ISB_THORAX_KEYS, LANDMARK_ROLES
from pipeline.core.markers.models import SUPPORTS

#: ISB thorax role -> the labels that fill it, in preference order (ISB's own, then Plug-in Gait's).
THORAX_LABELS = {"ij": ("IJ", "CLAV"), "px": ("PX", "XP", "STRN"), "c7": ("C7",), "t8": ("T8", "T10")}
#: Sternum markers of a ``sternum_acromions`` trunk.
STERNUM_LABELS = ("STRN", "STER", "IJ", "CLAV")
#: Arm-side label stems (after the ``R``/``L`` prefix) of each role; a trailing number is a cluster's marker.
ACROMION_SINGLE = ("AC", "ACR", "SHO", "AA")
ACROMION_CLUSTER = ("SHO", "ACR", "AC")
CLUSTERS = {"upper_arm": ("UAR", "UA", "UPA", "HUM"), "forearm": ("LAR", "FA", "FAR", "FRA"),
            "hand": ("HAN", "HA", "HND")}
#: Single markers a segment may carry beside or instead of a cluster.
SEGMENT_SINGLES = {"upper_arm": ("UPA",), "forearm": ("FRA",), "hand": ("FIN", "MC2", "MC5", "MCP2", "MCP5")}
LANDMARK_STEMS = {
    "greater_tubercle": ("GTH", "GT", "GTUB"),
    "lateral_epicondyle": ("LE", "LEP", "EL", "ELB"),
    "medial_epicondyle": ("ME", "MEP", "EM"),
    "radial_styloid": ("RS", "SPR", "RSP", "WRA"),
    "ulnar_styloid": ("US", "SPU", "USP", "WRB"),
}
#: A rigid chest plate's numbered markers (the paper's Phase Space set: chest_1..chest_4).
PLATE_LABEL = r"(chest|plate|trunk)_?\d+"
#: Finger and thumb markers: imported, not modelled.
EXTRA_STEMS = ("FTP", "FB", "THUM", "THB", "FT", "TH")

ROLE_HELP = {
    "greater_tubercle": "greater tubercle of the humerus (shoulder centre: model.shoulder_inset_mm medial of it)",
    "acromion": "acromion, where no greater tubercle is marked (shoulder centre: model.acromion_inset_mm below)",
    "lateral_epicondyle": "lateral epicondyle of the humerus (elbow)",
    "medial_epicondyle": "medial epicondyle (optional: without it the elbow is model.elbow_inset_mm medial of the "
                         "lateral one)",
    "radial_styloid": "radial styloid (wrist)",
    "ulnar_styloid": "ulnar styloid (wrist)",
}


@dataclass
class Guess:
    """The roles read from a recording's labels; an absent key is not guessed (a template then has ``~``)."""

    side: str
    trunk_kind: str | None = None
    trunk: dict[str, str | list[str]] = field(default_factory=dict)
    segments: dict[str, list[str]] = field(default_factory=dict)
    landmarks: dict[str, str] = field(default_factory=dict)
    extra_markers: list[str] = field(default_factory=list)
    why: dict[str, str] = field(default_factory=dict)  # key -> what the guess rests on

    @property
    def used(self) -> set[str]:
        names: set[str] = set(self.extra_markers) | set(self.landmarks.values())
        for v in self.trunk.values():
            names |= {v} if isinstance(v, str) else set(v)
        for markers in self.segments.values():
            names |= set(markers)
        return names


def _side(labels: tuple[str, ...]) -> str:
    counts = {s: sum(1 for n in labels if re.fullmatch(f"{s}[A-Z]{{2}}.*", n)) for s in "RL"}
    return "L" if counts["L"] > counts["R"] else "R"


def _first(labels: set[str], candidates: tuple[str, ...]) -> str | None:
    return next((c for c in candidates if c in labels), None)


def _cluster(labels: tuple[str, ...], prefix: str, stems: tuple[str, ...]) -> list[str]:
    """The numbered markers ``<prefix><stem><n>`` of the first stem that has any, in the recording's order."""
    for stem in stems:
        found = [n for n in labels if re.fullmatch(f"{re.escape(prefix + stem)}\\d+", n)]
        if found:
            return found
    return []


def guess_roles(labels: tuple[str, ...]) -> Guess:
    """Roles for a recording's labels (module docstring): a trunk, segments, landmarks, extra markers."""
    have = set(labels)
    side = _side(labels)
    g = Guess(side=side)
    thorax = {k: _first(have, v) for k, v in THORAX_LABELS.items()}
    left_ac, right_ac = (_cluster(labels, p, ACROMION_CLUSTER) for p in ("L", "R"))
    sternum = _first(have, STERNUM_LABELS)
    if sternum and len(left_ac) >= 3 and len(right_ac) >= 3:
        g.trunk_kind = "sternum_acromions"
        g.trunk = {"sternum": sternum, "left_acromion": left_ac, "right_acromion": right_ac}
        g.why["trunk"] = f"a sternum marker {sternum} and two numbered acromion clusters (UE-ADL style)"
    elif len(plate := [n for n in labels if re.fullmatch(PLATE_LABEL, n, re.IGNORECASE)]) >= 3:
        g.trunk_kind = "plate"
        g.trunk = {"markers": plate}
        g.why["trunk"] = f"{len(plate)} numbered chest-plate markers"
    elif all(thorax.values()):
        g.trunk_kind = "isb_thorax"
        g.trunk = {k: str(v) for k, v in thorax.items()}
        g.why["trunk"] = "the ISB thorax's four markers (" + ", ".join(str(v) for v in thorax.values()) + ")"
        acromion = _cluster(labels, side, ACROMION_CLUSTER) or _first(have, tuple(side + s for s in ACROMION_SINGLE))
        if acromion:
            g.trunk["acromion"] = acromion
    # Protocols that track bony landmarks (ISB, Plug-in Gait) put them on the segments too; cluster protocols
    # mark them in the static trial only.
    tracked = g.trunk_kind == "isb_thorax"
    for role, stems in LANDMARK_STEMS.items():
        found = _first(have, tuple(side + s for s in stems))
        if found:
            g.landmarks[role] = found
    if "greater_tubercle" not in g.landmarks:
        acromion = g.trunk.get("acromion")
        if isinstance(acromion, str):
            g.landmarks = {"acromion": acromion, **g.landmarks}
    g.landmarks = {r: g.landmarks[r] for r in LANDMARK_ROLES if r in g.landmarks}
    on_segment = {"upper_arm": ("lateral_epicondyle", "medial_epicondyle"),
                  "forearm": ("radial_styloid", "ulnar_styloid"), "hand": ()}
    for s in SUPPORTS:
        markers = _cluster(labels, side, CLUSTERS[s]) or _cluster(labels, "", (f"{s}_",))
        markers += [side + m for m in SEGMENT_SINGLES[s] if side + m in have and side + m not in markers]
        if tracked:
            markers += [g.landmarks[r] for r in on_segment[s] if r in g.landmarks]
        if markers:
            g.segments[s] = markers
    g.extra_markers = [n for n in labels if n.startswith(side) and n[1:] in EXTRA_STEMS and n not in g.used]
    return g


def _flow(names: str | list[str] | tuple[str, ...]) -> str:
    """A YAML flow list of labels (one label as itself)."""
    return names if isinstance(names, str) else "[" + ", ".join(names) + "]"


def _line(key: str, value: str, comment: str, indent: int = 2, width: int = 34, limit: int = 110) -> str:
    """``key: value`` with its comment beside it, or above it (wrapped) where the line would pass ``limit``."""
    text = f"{' ' * indent}{key}: {value}"
    if not comment:
        return text
    beside = f"{text:<{width}} # {comment}"
    if len(beside) <= limit:
        return beside
    above = textwrap.wrap(comment, limit - indent - 2)
    return "\n".join([*(f"{' ' * indent}# {line}" for line in above), text])


def file_patterns(name: str) -> tuple[str | None, str | None, str | None]:
    """(trial pattern, static pattern, task label) guessed from a file name.

    The first run of digits is the subject and the last the rep; between them, after a separator,
    the task label, and before the rep a separator and at most three letters (``S01_reach_2.c3d``,
    ``S01_T09_R1.c3d``, ``subj03_task12_rep2.csv``, ``ADL001FR1.csv``). A name ending in ``static``
    gives the static pattern and a trial pattern with ``_`` before the rep.
    """
    ext = "\\.(c3d|trc|csv)$"
    m = re.fullmatch(r"(?P<pre>\D*?)(?P<subject>\d+)(?P<s1>[_-]?)static\.\w+", name, re.IGNORECASE)
    if m is not None:
        pre, s1 = re.escape(m["pre"]), re.escape(m["s1"])
        return (f"^{pre}(?P<subject>\\d+){s1}(?P<task>[A-Za-z]+)_(?P<rep>\\d+){ext}",
                f"^{pre}(?P<subject>\\d+){s1}static{ext}", None)
    m = re.fullmatch(r"(?P<pre>\D*?)(?P<subject>\d+)(?P<s1>[_-]?)(?P<task>[A-Za-z0-9]*?[A-Za-z0-9])"
                     r"(?P<s2>(?:[_-][A-Za-z]{0,3})?)(?P<rep>\d+)\.\w+", name)
    if m is None:
        return None, None, None
    task = m["task"]
    group = "[A-Za-z]+" if task.isalpha() else "\\d+" if task.isdigit() else "[A-Za-z0-9]+"
    pre, s1, s2 = re.escape(m["pre"]), re.escape(m["s1"]), re.escape(m["s2"])
    return (f"^{pre}(?P<subject>\\d+){s1}(?P<task>{group}){s2}(?P<rep>\\d+){ext}",
            f"^{pre}(?P<subject>\\d+){s1}static{ext}", task)


def _quote(pattern: str) -> str:
    return "'" + pattern.replace("'", "''") + "'"


def template_text(labels: tuple[str, ...], source: Path) -> str:
    """The marker-set skeleton (module docstring) for a recording ``source`` with ``labels``."""
    g = guess_roles(labels)
    trial, static, task = file_patterns(source.name)
    unused = [n for n in labels if n not in g.used]
    out = [
        f"# A marker-set file drafted by `python -m pipeline.markerset template` from {source.name}.",
        "# Every key of the schema is here (pipeline/core/markers/markerset.py; README.md, \"Bringing a lab's",
        "# data\"). Lines marked GUESS were read from the labels: check each one. A value ~ is empty and must",
        "# be filled in (the loader names the key). Then check it on the folder, without importing:",
        "#   python -m pipeline.markerset check <folder> --markerset <this file>",
        "#",
        f"# The recording's {len(labels)} labels:",
        *(f"#   {line}" for line in _wrap(labels)),
        "# Not given a role below (extra_markers imports them unmodelled; others are dropped):",
        *(f"#   {line}" for line in _wrap(unused or ["(none)"])),
        "",
        _line("name", "mylab", "fill in: letters, digits, '_', '.', '-' (the raw manifest's marker_set.name)", 0),
        _line("description", "''", "one line of text: the lab, the system, the arm", 0),
        "",
        "files:                            # matched against each file's name (folders are searched recursively)",
    ]
    if trial:
        out.append(_line("trial", _quote(trial), "GUESS from the file name: named groups subject (digits), task "
                                                 "(looked up in tasks), rep (digits)"))
    else:
        out.append(_line("trial", "~", "a regular expression with the named groups (?P<subject>\\d+), "
                                       "(?P<task>...), (?P<rep>\\d+)"))
    static_comment = ("the static trial (group subject); without it the cluster model is built from the "
                      "stillest window of each subject's trials")
    if static:
        out.append(_line("static", _quote(static), f"GUESS: {static_comment}"))
    else:
        out.append(_line("static", "~", static_comment))
    out += [
        _line("keep", "{}", "group: value a trial's other named groups must have, e.g. {side: R}"),
        _line("ignore", "[]", "regular expressions of file names that are not recordings, e.g. 'angles\\.csv$'"),
        "",
        "tasks:                            # recorded task label (the task group's text) -> the task it is",
        "  # one line per recorded task: label: <Table 5 id 1-30> or label: {task: <id>, label: <description>};",
        "  # a lab's own task: label: {id: <31-127>, name: <description>, class: <a class of your own, or null>}",
    ]
    out.append(_line(task or "reach", "~", ("GUESS: the task label of " + source.name if task else
                                            "an example label") + "; fill in its task id"))
    out += ["", *_trunk_lines(g), "", "segments:                         # the markers on each segment (a cluster "
            "model measures their places in the static posture)"]
    for s in SUPPORTS:
        out.append(f"  {s}:")
        if s in g.segments:
            why = "GUESS: the " + s.replace("_", " ") + "'s markers"
            if g.trunk_kind == "isb_thorax" and s in ("upper_arm", "forearm"):
                why += ", its landmarks among them (tracked in every trial, as ISB and Plug-in Gait do)"
            out.append(_line("markers", _flow(g.segments[s]), why, 4))
            if g.trunk_kind == "plate":
                out.append(_line("layout_mm", "~", "rigid_support: one [x, y, z] row per marker, support-local mm "
                                                   "(x across the segment, y along it, z away from the skin)", 4))
        else:
            out.append(_line("markers", "[]", "one marker or more on the " + s.replace("_", " ") +
                             " (three or more for model.functional_joints)", 4))
    out += ["", _line("extra_markers", _flow(g.extra_markers),
                      ("GUESS: finger / thumb markers: " if g.extra_markers else "") +
                      "imported into the raw dataset, not modelled", 0), ""]
    if g.trunk_kind == "plate":
        out += [_line("landmarks", "{}", "a rigid_support model uses none (its layouts are known); a cluster "
                                          "model names greater_tubercle or acromion, lateral_epicondyle, "
                                          "medial_epicondyle, radial_styloid, ulnar_styloid", 0)]
    else:
        out += _landmark_lines(g)
    out += ["", *_model_lines(g), "",
            "lab:                              # the lab's axes (pipeline/core/markers/lab_axes.py)",
            _line("up", DEFAULT_UP, f"the default; the lab axis that points up, one of {', '.join(AXES)} "
                                    "(+y for OpenSim); the import checks it against each subject's trunk, and "
                                    "check names the axis the data suggests"),
            "  # forward: +y                    # optional: which lab axis points forward (changes no angle)", ""]
    return "\n".join(out)


def _landmark_lines(g: Guess) -> list[str]:
    out = []
    out.append("landmarks:                        # the joint centres' first estimates (may also be "
               "trunk or segment markers)")
    for role in LANDMARK_ROLES:
        if role in g.landmarks:
            out.append(_line(role, g.landmarks[role], f"GUESS: {ROLE_HELP[role]}"))
        elif role in ("acromion", "greater_tubercle", "medial_epicondyle") and (
                role == "medial_epicondyle" or {"acromion", "greater_tubercle"} & set(g.landmarks)):
            # Optional, or the other shoulder landmark is given: left as a comment, so the file loads.
            out.append(_line(f"# {role}", "~", ROLE_HELP[role]))
        else:
            out.append(_line(role, "~", ROLE_HELP[role] + ("; give greater_tubercle or acromion, not both"
                                                           if role in ("greater_tubercle", "acromion") else "")))
    return out


def _wrap(names: list[str] | tuple[str, ...], width: int = 96) -> list[str]:
    """Labels as comma-separated lines of at most ``width`` characters."""
    return textwrap.wrap(", ".join(names), width, break_on_hyphens=False) or [""]


def _trunk_lines(g: Guess) -> list[str]:
    head = "trunk:                            # the trunk reference: its frame is the arm's base frame"
    kinds = ("one of isb_thorax (IJ, PX, C7, T8 and an acromion), sternum_acromions (a sternum marker, "
             "two acromion clusters), plate (a rigid plate of known layout)")
    if g.trunk_kind is None:
        return [head, _line("kind", "~", kinds),
                *(f"  # {k}: ~                          # isb_thorax: ISB's {k.upper()} marker"
                  for k in ISB_THORAX_KEYS),
                "  # acromion: ~                    # isb_thorax: the arm-side acromion (one marker or a cluster)",
                "  # sternum: ~                     # sternum_acromions: the sternum marker",
                "  # left_acromion: []              # sternum_acromions: the left acromion cluster",
                "  # right_acromion: []             # sternum_acromions: the right acromion cluster",
                "  # markers: []                    # plate: its markers, and layout_mm: one [x, y, z] row each (mm)"]
    out = [head, _line("kind", g.trunk_kind, f"GUESS from {g.why['trunk']}; {kinds}")]
    if g.trunk_kind == "plate":
        out.append(_line("markers", _flow(g.trunk["markers"]), "GUESS: the plate's markers"))
        out.append(_line("layout_mm", "~", "one [x, y, z] row per marker in the plate's frame (x right, y forward, "
                                           "z up; mm)"))
    elif g.trunk_kind == "isb_thorax":
        for k in ISB_THORAX_KEYS:
            out.append(_line(k, str(g.trunk[k]), f"GUESS: ISB's {k.upper()}"))
        acromion = g.trunk.get("acromion")
        if acromion is None:
            out.append("  # acromion: ~                    # the arm-side acromion marker (or a cluster of 3 or "
                       "more), for a moving shoulder")
        else:
            out.append(_line("acromion", _flow(acromion),
                             "GUESS: the arm-side acromion (one marker or a cluster of 3 or more)"))
    else:
        out.append(_line("sternum", str(g.trunk["sternum"]), "GUESS: the sternum marker"))
        for k in ("left_acromion", "right_acromion"):
            out.append(_line(k, _flow(g.trunk[k]), f"GUESS: the {k.split('_')[0]} acromion cluster"))
    return out


def _model_lines(g: Guess) -> list[str]:
    # The marker a moving shoulder follows (MarkerSet.trunk.arm_side_acromion): one marker or a cluster of 3+.
    acromion = g.trunk.get("acromion" if g.trunk_kind == "isb_thorax" else "right_acromion", [])
    moving = isinstance(acromion, str) or len(acromion) >= 3
    functional = len(g.segments) == 3 and all(len(m) >= 3 for m in g.segments.values())
    head = "model:                            # the marker model (pipeline/core/markers/clusters.py, models.py)"
    if g.trunk_kind == "plate":
        return [head, _line("kind", "rigid_support", "GUESS: a plate trunk: supports of known layout_mm"),
                "  # nominal: {l_ua_mm: 300.0, ...}  # optional: the 14 parameters' first estimate "
                "(pipeline/core/markers/models.py PARAM_NAMES)"]
    out = [head, _line("kind", "cluster", "GUESS: cluster (layouts from each subject's static posture) or "
                                          "rigid_support (a plate trunk and supports of known layout_mm)")]
    out.append(_line("shoulder_inset_mm", "25.0", "medial distance from the greater tubercle to the shoulder "
                                                  "centre (mm)"))
    out.append(_line("acromion_inset_mm", "50.0", "the shoulder centre below the acromion landmark (mm)"))
    out.append(_line("elbow_inset_mm", "35.0", "lateral epicondyle to the elbow centre without a medial "
                                               "epicondyle (mm)"))
    out.append(_line("moving_shoulder", "true" if moving else "false",
                     ("GUESS: " if moving else "") + "the shoulder centre follows the arm-side acromion"))
    out.append(_line("functional_joints", "true" if functional else "false",
                     ("GUESS: " if functional else "") + "joint centres from the recorded motion (3+ markers on "
                                                         "every segment)"))
    return out
