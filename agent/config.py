"""The brain's view of a robot config: the sections the agent, planner, perception and executor read.

A robot config file is this with each device's own section (`camera:`, `base:`) and the simulator's error model;
`agent.app.robot_config` loads and checks files. Angles in the YAML are degrees (a person writes them); the objects
expose radians where code uses them. Relative paths (templates, calibration files, models) are resolved against the
config file's folder.
"""

from __future__ import annotations

import math
import re
from dataclasses import field, replace
from pathlib import Path
from typing import Annotated, Literal

from agent.depth_source import DepthSource
from agent.plan_method import Method
from agent.kernel.camera_config import CameraConfig
from agent.kernel.config_error import MISSING, shown
from agent.kernel.validation import invalid, section, spec
from agent.kernel.wheel_base import WheelBaseConfig

PlanMethod = Method
MAX_DEPTH_M = 1000.0  # farther than a camera reads a sign
MAX_COORDINATE_M = 10_000.0  # a map pose, as a world's coordinates (mocks/world.py): within 10 km of the origin
InputMean = Annotated[float, spec(ge=0, le=1, doc="the mean of an RGB channel in [0, 1]")]
InputStd = Annotated[float, spec(gt=0, le=1, doc="the spread an RGB channel in [0, 1] is divided by")]
DetectionScale = Annotated[float, spec(gt=0, le=4)]


@section
class MonocularDepthConfig:
    """A monocular depth network and how to read its output."""

    model: str | None = None
    # metric: output is metres; normalized: output in [0, 1] (1 = far) times scale_m, as the paper's Taskonomy net;
    # inverse_relative: MiDaS / Depth-Anything style relative inverse depth, metres = 1 / (scale * out + shift).
    output: Literal["metric", "normalized", "inverse_relative"] = "normalized"
    scale_m: float = spec(19.2, gt=0, le=MAX_DEPTH_M, doc="the paper's distance correction M")
    # 1 / metres per unit of output, and 1 / metres: within these a net's output of about 1 is 1 mm or farther
    inverse_scale: float = spec(1.0, gt=0, le=1000)
    inverse_shift: float = spec(0.0, ge=-1000, le=1000)
    input_width: int = spec(256, ge=16, le=4096)
    input_height: int = spec(256, ge=16, le=4096)
    # The net's input: RGB in [0, 1], minus mean, over std, per channel. The default maps to [-1, 1] (Taskonomy);
    # MiDaS / Depth Anything use the ImageNet values (0.485, 0.456, 0.406) / (0.229, 0.224, 0.225).
    input_mean: tuple[InputMean, InputMean, InputMean] = (0.5, 0.5, 0.5)
    input_std: tuple[InputStd, InputStd, InputStd] = (0.5, 0.5, 0.5)


@section
class DepthConfig:
    source: DepthSource = "sim"
    monocular: MonocularDepthConfig = field(default_factory=MonocularDepthConfig)
    # A network (or stereo) that cannot measure a sign - no valid depth on it, no facade beside it - or measures it
    # doubtfully leaves it to geometry: the vanishing lines, the board height, the ground line.
    fallback: Literal["none", "geometric"] = "none"
    fallback_below: float = spec(0.3, ge=0, le=1, doc="a measurement less confident than this falls back too")
    # With the geometric fallback, a confident network measurement can be checked against geometry too: where their
    # z-depths differ by more than this share, the network's scale is taken to be wrong and geometry's kept.
    cross_check: float | None = spec(None, gt=0, le=10, doc="relative z-depth gap beyond which geometry overrides")

    def __post_init__(self) -> None:
        if self.cross_check is not None and self.fallback != "geometric":
            raise invalid("cross_check", self.cross_check, "checks against geometry: set depth.fallback: geometric")


@section
class ExecutorConfig:
    rate_hz: float = spec(50.0, ge=1, le=1000)
    position_tolerance_m: float = spec(0.02, gt=0, le=1)
    heading_tolerance_deg: float = spec(1.0, gt=0, le=30)
    time_factor: float = spec(2.0, ge=1, le=20, doc="time allowance = expected duration x factor + margin")
    time_margin_s: float = spec(2.0, ge=0, le=120)
    stall_time_s: float = spec(0.1, gt=0, le=60, doc="commanded motion without encoder progress for this long is a "
                                                  "stall (a blocked wheel): the wheels get zero within ~200 ms")
    slip_tolerance: float = spec(0.5, gt=0, le=10, doc="relative wheel-speed divergence that counts as slip")
    slip_cycles: int = spec(10, ge=1, le=10000)
    max_drive_m: float | None = spec(None, gt=0, le=1000,
                                     doc="the longest drive one command may ask for; longer ones are refused")

    @property
    def heading_tolerance_rad(self) -> float:
        return math.radians(self.heading_tolerance_deg)


@section
class PlannerConfig:
    method: PlanMethod = "exact"
    optimal_ratio: float = spec(0.10, gt=0, lt=1, doc="the sign's optimal share of the image height")
    center_tolerance_deg: float = spec(2.0, ge=0, le=45, doc="below this the POI counts as 'in center'")


@section
class AgentConfig:
    search_step_deg: float = spec(30.0, gt=0, le=180)
    max_replans: int = spec(2, ge=0, le=20)
    verify_center_tolerance_deg: float = spec(5.0, gt=0, le=45)
    verify_ratio_tolerance: float = spec(0.10, gt=0, le=1, doc="relative tolerance on the height ratio")
    verify_normal_tolerance_deg: float = spec(6.0, gt=0, le=90,
                                              doc="how far off the sign's normal the final view may be")
    # DONE is a claim about the pose: the final look's own estimate of the way left to the viewpoint must be within
    # these (the benchmark's strict criterion). It also accepts a view the checks above reject once re-plans run out.
    done_tolerance_m: float = spec(1.0, gt=0, le=10, doc="largest estimated distance left to the viewpoint at DONE")
    done_tolerance_deg: float = spec(15.0, gt=0, le=90, doc="largest estimated heading left at DONE")
    accept_score: float = spec(0.5, gt=0, le=1, doc="the paper's template-matching acceptance threshold")
    # A full turn without a match: drive towards the best candidate and look again (a far sign reads garbled).
    approach_min_score: float = spec(0.2, gt=0, le=1, doc="a candidate this good is worth a closer look")
    approach_step_m: float = spec(4.0, gt=0, le=50, doc="how far to drive towards it")
    approach_standoff_m: float = spec(6.0, ge=0, le=50, doc="never closer than this to the candidate")
    max_approaches: int = spec(2, ge=0, le=10)
    # A full turn without a match: turn once more, detecting at every scale over the whole frame (several times
    # slower per view; reads far signs the fast pass gives no response to), before any closer look.
    thorough_search: bool = True
    # A viewpoint planned from a wrong facade normal is off by its distance from the sign times the error, and the
    # sign is then read too obliquely to re-plan: with a doubtful normal, drive along the line of sight first (the
    # sign stays in view) and measure the normal again from there.
    doubtful_normal_confidence: float = spec(0.5, ge=0, le=1, doc="a facade fit less confident than this is doubtful")
    doubtful_normal_change_deg: float = spec(15.0, gt=0, le=90,
                                             doc="... and so is a fit that moved more than this over the centring turn")
    # (reading each crop stretched too, the reader takes signs up to about 77° off their normal: Pharmacy on the
    # second street, 76.7° by the renderer's truth; at 75° that true normal was doubted and the sign lost)
    doubtful_normal_view_angle_deg: float = spec(80.0, gt=0, le=90,
                                                 doc="... and a normal saying the sign was read more obliquely")
    # A geometric depth source without the board's height scales the sign by the ground line under it, which may be
    # a kerb or a joint: drive this far toward the sign first and take the scale from how much it grew.
    parallax_leg_m: float = spec(1.5, gt=0, le=20, doc="longest measuring leg toward a sign scaled by the ground only")


TESSERACT_LANGUAGE = re.compile(r"[A-Za-z0-9_]+(/[A-Za-z0-9_]+)?")  # "kor", "chi_sim", "script/Hangul"


@section
class FallbackReaderConfig:
    """A second recogniser for the text boxes the main one reads empty or less confident than `below`: the
    scripts its dictionary lacks (PP-OCRv4 has no Hangul syllables). Its read replaces the main one's when it is
    the more confident. `kind: tesseract` runs the `tesseract` program with `languages` (`tesseract
    --list-langs`; Debian: apt-get install tesseract-ocr tesseract-ocr-kor)."""

    kind: Literal["tesseract"]
    languages: tuple[str, ...]
    below: float = spec(0.9, gt=0, le=1, doc="a main read less confident than this is read again")

    def __post_init__(self) -> None:
        if not self.languages:
            raise invalid("languages", [], "expected at least one language, e.g. [kor]")
        for i, language in enumerate(self.languages):
            if not TESSERACT_LANGUAGE.fullmatch(language):
                raise invalid(f"languages[{i}]", language, "a language as `tesseract --list-langs` names it "
                                                          "(letters, digits, '_'), e.g. kor")


@section
class PerceptionConfig:
    detection_scales: tuple[DetectionScale, ...] = (1.0, 2.0)
    # refine: the smallest scale sees the whole frame, larger ones only where it saw text it could not resolve
    # (fast); full: every scale sees the whole frame (finds even text the smallest scale gives no response to).
    multiscale: Literal["refine", "full"] = "refine"
    detection_threshold: float = spec(0.3, gt=0, lt=1)
    box_threshold: float = spec(0.5, gt=0, lt=1)
    min_text_height_px: int = spec(6, ge=1, le=500)
    model_dir: str | None = None
    det_model: str | None = None
    rec_model: str | None = None
    embedding_model: str | None = None
    normal_source: Literal["fit", "sim", "model"] = "fit"
    normal_model: str | None = None
    # With normal_source fit: the facade normal from its vanishing lines too (what depth.source geometric uses),
    # kept where it is surer than the fit to depth. No model files; ~8 ms a measurement.
    vanishing_normals: bool = False
    fallback_reader: FallbackReaderConfig | None = None

    def __post_init__(self) -> None:
        if not self.detection_scales:
            raise invalid("detection_scales", MISSING, "expected at least one scale")
        if self.vanishing_normals and self.normal_source != "fit":
            raise invalid("vanishing_normals", True, f"a rival to the normal fitted to depth: with normal_source "
                                                     f"{self.normal_source} there is none (set normal_source: fit)")


@section
class MapPose:
    x_m: float = spec(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M)
    y_m: float = spec(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M)
    yaw_deg: float = spec(ge=-360, le=360)


@section
class PoiConfig:
    name: str
    text: str
    templates: tuple[str, ...] = ()
    sign_height_m: float | None = spec(None, gt=0, le=20)
    map_pose: MapPose | None = None


@section
class RobotConfig:
    """A robot. `camera` and `base` are each device's own section; `source` is the file it was read from, set by
    the loader (relative paths resolve against its folder)."""

    name: str
    camera: CameraConfig
    base: WheelBaseConfig
    depth: DepthConfig = field(default_factory=DepthConfig)
    executor: ExecutorConfig = field(default_factory=ExecutorConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    agent: AgentConfig = field(default_factory=AgentConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    pois: tuple[PoiConfig, ...] = ()
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        names = [p.name for p in self.pois]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise invalid("pois", MISSING, f"duplicate POI name(s) {', '.join(shown(d) for d in dupes)}")

    def resolve(self, relative: str) -> Path:
        """A path from the config, relative to the config file's folder."""
        p = Path(relative).expanduser()
        return p if p.is_absolute() else Path(self.source).resolve().parent / p

    def with_overrides(self, *, depth_source: DepthSource | None = None, method: PlanMethod | None = None,
                       base: WheelBaseConfig | None = None) -> "RobotConfig":
        """The same robot with the depth source, planning method or base section swapped (nothing else)."""
        cfg = self
        if base is not None:
            cfg = replace(cfg, base=base)
        if depth_source is not None:
            cfg = replace(cfg, depth=replace(cfg.depth, source=depth_source))
        if method is not None:
            cfg = replace(cfg, planner=replace(cfg.planner, method=method))
        return cfg
