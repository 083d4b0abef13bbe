"""Options of the synth stage: the synthetic Phase-Space marker dataset."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from pipeline.config.checks import require


class ExportFormat(StrEnum):
    """A copy of the dataset in a lab's exchange format, beside its raw files."""

    none = "none"  # no export
    c3d = "c3d"  # one C3D file per trial in data/raw/<name>/<key>/c3d/ (read back with dataset.markerset=phase_space)
    trc = "trc"  # one OpenSim TRC file per trial in data/raw/<name>/<key>/trc/ (read back the same way)


#: The up axes an export's lab may have (the marker-set file's ``lab.up`` values).
EXPORT_AXES = ("+x", "-x", "+y", "-y", "+z", "-z")


@dataclass
class MotionConfig:
    """How movements vary between subjects and repetitions."""

    scripts_file: str = "conf/synth/tasks.yaml"  # task scripts (phases between key poses)
    key_poses_file: str = "conf/synth/key_poses.yaml"  # named joint-space key poses
    # a trial's total duration is kept in this range
    duration_range_s: list[float] = field(default_factory=lambda: [2.0, 10.0])
    rest_s: list[float] = field(default_factory=lambda: [0.3, 0.6])  # still time before and after the movement
    pose_sd_subject_rad: float = 0.08  # a subject's own style: offset of each key pose, per joint
    pose_sd_rep_rad: float = 0.03  # repetition-to-repetition scatter of each key pose, per joint
    speed_sd_subject: float = 0.15  # log-sd of a subject's overall speed factor
    speed_sd_rep: float = 0.06  # log-sd of a repetition's speed factor
    phase_sd: float = 0.10  # log-sd of each phase's duration
    # blending of consecutive movements (fraction)
    overlap_range: list[float] = field(default_factory=lambda: [0.0, 0.25])
    amplitude_sd: float = 0.15  # relative scatter of oscillation amplitudes

    def __post_init__(self) -> None:
        d, r = self.duration_range_s, self.rest_s
        require(len(d) == 2 and 0 < d[0] < d[1], "synth.motion.duration_range_s", d,
                "must be [low, high] with 0 < low < high")
        require(len(r) == 2 and 0 <= r[0] <= r[1], "synth.motion.rest_s", r,
                "must be [low, high] with 0 <= low <= high")
        for name in ("pose_sd_subject_rad", "pose_sd_rep_rad", "speed_sd_subject", "speed_sd_rep", "phase_sd",
                     "amplitude_sd"):
            require(getattr(self, name) >= 0, f"synth.motion.{name}", getattr(self, name),
                    "must be >= 0 (a standard deviation)")


@dataclass
class SubjectsConfig:
    """How subjects' bodies and marker placements vary (mm, rad)."""

    l_ua_mean_mm: float = 300.0  # upper arm length
    l_ua_sd_mm: float = 20.0
    l_ua_range_mm: list[float] = field(default_factory=lambda: [260.0, 340.0])
    l_fa_mean_mm: float = 255.0  # forearm length
    l_fa_sd_mm: float = 16.0
    l_fa_range_mm: list[float] = field(default_factory=lambda: [220.0, 290.0])
    length_correlation: float = 0.6  # tall people have both segments long
    shoulder_sd_mm: list[float] = field(default_factory=lambda: [15.0, 12.0, 12.0])  # offset t around nominal
    support_along_sd_mm: float = 10.0  # support placement along its segment
    support_angle_sd_rad: float = 0.12  # support rotation about its segment
    support_radial_sd_mm: float = 4.0  # support distance from the segment axis


@dataclass
class TrunkConfig:
    """Trunk sway and turn: the chest plate moves in the lab frame."""

    sway_mm: float = 6.0  # amplitude of the chest plate's translation sway
    sway_deg: float = 2.0  # amplitude of its rotation sway (turn, lean, roll)
    sway_freq_hz: list[float] = field(default_factory=lambda: [0.1, 0.5])  # range of sway frequencies
    heading_range_deg: list[float] = field(default_factory=lambda: [-15.0, 15.0])  # subject's facing in the lab
    chest_height_mm: float = 1250.0  # chest plate height in the lab


@dataclass
class OcclusionConfig:
    """Runs of missing samples (NaN), per marker."""

    arm_rate_per_s: float = 0.08  # gap starts per second, each upper-arm / forearm marker
    hand_rate_per_s: float = 0.25  # hand markers are hidden more often
    chest_rate_per_s: float = 0.03  # chest plate markers
    mean_gap_s: float = 0.15  # mean gap length
    max_gap_s: float = 0.6  # longest gap
    support_gap_rate_per_s: float = 0.0  # whole-support dropouts (all markers of one support at once)

    def __post_init__(self) -> None:
        for name in ("arm_rate_per_s", "hand_rate_per_s", "chest_rate_per_s", "support_gap_rate_per_s"):
            require(getattr(self, name) >= 0, f"synth.occlusion.{name}", getattr(self, name), "must be >= 0")
        for name in ("mean_gap_s", "max_gap_s"):
            require(getattr(self, name) > 0, f"synth.occlusion.{name}", getattr(self, name), "must be > 0")


@dataclass
class SynthConfig:
    """Synthetic dataset generation (paper: 33 subjects x 30 tasks x 3 reps, Phase Space at 100 Hz)."""

    rate_hz: float = 100.0  # sampling rate
    noise_mm: float = 0.5  # Gaussian measurement noise, per coordinate
    motion: MotionConfig = field(default_factory=MotionConfig)
    subjects: SubjectsConfig = field(default_factory=SubjectsConfig)
    trunk: TrunkConfig = field(default_factory=TrunkConfig)
    occlusion: OcclusionConfig = field(default_factory=OcclusionConfig)
    # none | c3d | trc: also write every trial as a C3D or TRC file (data/raw/<name>/<key>/c3d/ or trc/)
    export: ExportFormat = ExportFormat.none
    # the export's lab up axis (+z: the project's frame); another (e.g. +y, OpenSim's) writes the files turned into
    # that lab (in <fmt>-up<axis>/, e.g. trc-up+y/) with the marker-set file that reads them back (markerset.yaml)
    export_up: str = "+z"

    def __post_init__(self) -> None:
        require(self.rate_hz > 0, "synth.rate_hz", self.rate_hz, "must be > 0")
        require(self.noise_mm >= 0, "synth.noise_mm", self.noise_mm, "must be >= 0")
        require(self.export_up in EXPORT_AXES, "synth.export_up", self.export_up, f"must be one of {EXPORT_AXES}")
        require(self.export_up == "+z" or self.export != ExportFormat.none, "synth.export_up", self.export_up,
                "turns an export: give synth.export=c3d or trc")
