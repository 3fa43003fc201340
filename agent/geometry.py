"""Viewpoint-path geometry: one POI observation in, a turn / drive / turn guidance command out.

Two planners behind one call (`plan_path`), both specified in docs/geometry.md:
- `exact`: the closed form. The camera goal is T = P + Z·λ_r/λ_or · n facing the sign; the base path is its SE(2)
  inverse through the camera mount, so executing the command lands the camera on T exactly.
- `paper`: the paper's equations (1)-(7) and six cases, made well defined by only the fixes geometry.md lists and
  keeping the square root of (2). It is the baseline; like the paper it plans for the camera as if it sat on the
  base's rotation centre, looking along the base's heading (the mount is ignored).

Frames: top view, x forward, y left, angles CCW-positive radians. Observations are in the camera frame (x along the
optical axis); commands are base turns (CCW) and a forward drive from the base's current pose. Pure math, no I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

from agent.kernel.poses import rotate, wrap_angle
from agent.plan_method import METHODS, Method

if TYPE_CHECKING:  # pure math: `gope plan` must not pay for the config engine
    from agent.kernel.camera_config import Mount

# A normal within this of unit length is normalised (rounding, float32 averages); anything further is refused,
# because a non-unit vector means the caller forgot to normalise an average or passed something else.
NORMAL_UNIT_TOLERANCE = 1e-3
# Closer than this to edge-on, the side the facade faces (the sign of n) is not observable.
MIN_VIEW_ANGLE_RAD = math.radians(1.0)
# The paper divides by tan∠EPB; below this the lateral offset (PB − CR)/tan∠EPB is numerically meaningless.
PAPER_MIN_TILT_RAD = 1e-6


def bearing_from_column(u: float, fx: float, cx: float) -> float:
    """Bearing (CCW, radians) of pixel column u: right of the principal point is negative."""
    if not (math.isfinite(u) and math.isfinite(cx)):
        raise ValueError(f"pixel column and principal point must be finite, got u={u!r}, cx={cx!r}")
    if not (math.isfinite(fx) and fx > 0):
        raise ValueError(f"focal length fx must be finite and > 0, got {fx!r}")
    return math.atan2(-(u - cx) / fx, 1.0)


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


@dataclass(frozen=True)
class PoiObservation:
    """What perception measured about the POI, in the top-view camera frame.

    bearing: radians, CCW-positive (right of the image centre is negative), |bearing| < 90°.
    z_depth: z-depth of the POI in metres. normal: facade normal (either sign; stored as a unit 2-tuple).
    height_ratio: POI image height / image height, in (0, 1]. center_z_depth: z-depth at the image centre in
    metres (only the paper method needs it; None when unknown).
    """

    bearing: float
    z_depth: float
    normal: tuple[float, float]
    height_ratio: float
    center_z_depth: float | None = None

    def __post_init__(self) -> None:
        bearing = _finite("bearing", self.bearing)
        if abs(bearing) >= math.pi / 2:
            raise ValueError(f"bearing {math.degrees(bearing):.1f}° puts the POI behind the camera (|bearing| >= 90°)")
        z_depth = _finite("z_depth", self.z_depth)
        if z_depth <= 0:
            raise ValueError(f"z_depth must be > 0 m, got {z_depth!r}")
        ratio = _finite("height_ratio", self.height_ratio)
        if not 0 < ratio <= 1:
            raise ValueError(f"height_ratio must be in (0, 1], got {ratio!r}")
        center = self.center_z_depth
        if center is not None:
            center = _finite("center_z_depth", center)
            if center <= 0:
                raise ValueError(f"center_z_depth must be > 0 m (or None when unknown), got {center!r}")
        object.__setattr__(self, "bearing", bearing)
        object.__setattr__(self, "z_depth", z_depth)
        object.__setattr__(self, "height_ratio", ratio)
        object.__setattr__(self, "center_z_depth", center)
        object.__setattr__(self, "normal", _unit_normal(self.normal))

    @property
    def poi_xy(self) -> tuple[float, float]:
        """The POI point P = Z · (1, tan bearing) in the camera frame."""
        return self.z_depth, self.z_depth * math.tan(self.bearing)


def _unit_normal(normal: Sequence[float]) -> tuple[float, float]:
    try:
        nx, ny = (float(v) for v in normal)
    except (TypeError, ValueError):
        raise ValueError(f"normal must be two numbers, got {normal!r}") from None
    if not (math.isfinite(nx) and math.isfinite(ny)):
        raise ValueError(f"normal must be finite, got ({nx!r}, {ny!r})")
    length = math.hypot(nx, ny)
    if abs(length - 1.0) > NORMAL_UNIT_TOLERANCE:
        raise ValueError(f"normal must be a unit vector (length within {NORMAL_UNIT_TOLERANCE} of 1), "
                         f"got ({nx:.4g}, {ny:.4g}) of length {length:.4g}")
    return nx / length, ny / length


@dataclass(frozen=True)
class CameraMount:
    """Camera pose on the base (metres, radians CCW), in the base frame."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            object.__setattr__(self, name, _finite(f"camera mount {name}", getattr(self, name)))

    @classmethod
    def from_config(cls, mount: Mount) -> "CameraMount":
        return cls(x=mount.x_m, y=mount.y_m, yaw=mount.yaw_rad)


@dataclass(frozen=True)
class PathCommand:
    """Base motion, executed in order from the current pose: turn center_turn, turn turn1, drive distance,
    turn turn2 (radians CCW, metres)."""

    center_turn: float
    turn1: float
    distance: float
    turn2: float
    method: str

    def __post_init__(self) -> None:
        for name in ("center_turn", "turn1", "distance", "turn2"):
            object.__setattr__(self, name, _finite(f"path {name}", getattr(self, name)))
        if self.distance < 0:
            raise ValueError(f"path distance must be >= 0 m, got {self.distance!r}")

    def describe(self, center_tolerance_rad: float = math.radians(2.0)) -> str:
        """The paper's guidance text, e.g. "1. Turn right by 30° for POI centralization 2. Go straight 6.4m in
        the direction of right 31° 3. Turn left by 72°"."""
        if abs(self.center_turn) < center_tolerance_rad:
            centring = "1. POI is in center"
        else:
            centring = f"1. {_turn_words(self.center_turn)} for POI centralization"
        return (f"{centring} 2. Go straight {self.distance:.1f}m in the direction of {_direction_words(self.turn1)} "
                f"3. {_turn_words(self.turn2)}")

    def as_dict(self) -> dict[str, float | str]:
        return {"center_turn_deg": math.degrees(self.center_turn), "turn1_deg": math.degrees(self.turn1),
                "distance_m": self.distance, "turn2_deg": math.degrees(self.turn2), "text": self.describe()}


def _side_and_degrees(angle: float) -> tuple[str, int]:
    """('left' | 'right' | '', whole degrees rounded half up); no side word when it rounds to 0°."""
    degrees = math.floor(abs(math.degrees(angle)) + 0.5)
    return ("" if degrees == 0 else "left" if angle > 0 else "right"), degrees


def _turn_words(angle: float) -> str:
    side, degrees = _side_and_degrees(angle)
    return f"Turn {side} by {degrees}°" if side else "Turn by 0°"


def _direction_words(angle: float) -> str:
    side, degrees = _side_and_degrees(angle)
    return f"{side} {degrees}°" if side else "0°"


def facing_normal(obs: PoiObservation) -> tuple[float, float]:
    """The facade normal flipped to point back toward the camera (n · P < 0); refuses an edge-on facade."""
    px, py = obs.poi_xy
    nx, ny = obs.normal
    cosine = (nx * px + ny * py) / math.hypot(px, py)
    if abs(cosine) < math.sin(MIN_VIEW_ANGLE_RAD):
        raise ValueError(f"normal ({nx:.3f}, {ny:.3f}) is within {math.degrees(MIN_VIEW_ANGLE_RAD):.0f}° of "
                         "perpendicular to the line of sight: the facade is seen edge-on and the side it faces "
                         "is unknown")
    return (-nx, -ny) if cosine > 0 else (nx, ny)


def _check_optimal_ratio(optimal_ratio: float) -> float:
    value = _finite("optimal_ratio", optimal_ratio)
    if not 0 < value < 1:
        raise ValueError(f"optimal_ratio must be in (0, 1), got {value!r}")
    return value


def camera_goal(obs: PoiObservation, optimal_ratio: float) -> tuple[tuple[float, float], float]:
    """The optimal camera viewpoint in the current camera frame: (T_xy, heading facing the sign).

    T = P + PT·n with PT = Z·λ_r/λ_or (the pinhole image height is proportional to 1 / z-depth).
    """
    ratio = _check_optimal_ratio(optimal_ratio)
    px, py = obs.poi_xy
    nx, ny = facing_normal(obs)
    standoff = obs.z_depth * obs.height_ratio / ratio
    return (px + standoff * nx, py + standoff * ny), math.atan2(-ny, -nx)


def apply_path(pose_xy_yaw: Sequence[float], cmd: PathCommand) -> tuple[float, float, float]:
    """The base pose (x, y, yaw) after executing `cmd` exactly from `pose_xy_yaw` (pure SE(2) composition)."""
    x, y, yaw = (_finite("pose", v) for v in pose_xy_yaw)
    yaw += cmd.center_turn + cmd.turn1
    x += cmd.distance * math.cos(yaw)
    y += cmd.distance * math.sin(yaw)
    return x, y, wrap_angle(yaw + cmd.turn2)


def _exact_centring_turn(obs: PoiObservation, mount: CameraMount) -> float:
    """Base rotation (about its center) that puts the POI on the camera's optical axis, in front of the camera.

    After rotating by θ the axis passes through P_b iff ρ·sin(φ_b − ψ_c − θ) = e, with e = cross(axis, t_c) the
    axis line's offset from the rotation centre; the principal root has the POI ahead of the camera.
    """
    px, py = rotate(mount.yaw, *obs.poi_xy)
    px, py = px + mount.x, py + mount.y
    rho, reach = math.hypot(px, py), math.hypot(mount.x, mount.y)
    # Points on the axis ahead of the camera are farther from the rotation centre than the camera itself.
    if rho <= reach:
        raise ValueError(f"POI {rho:.2f} m from the rotation centre is not beyond the camera ({reach:.2f} m): "
                         "no base rotation centres it in front of the camera")
    lateral = math.cos(mount.yaw) * mount.y - math.sin(mount.yaw) * mount.x
    return wrap_angle(math.atan2(py, px) - mount.yaw - math.asin(lateral / rho))


def _plan_exact(obs: PoiObservation, optimal_ratio: float, mount: CameraMount, center: bool) -> PathCommand:
    (tx, ty), heading = camera_goal(obs, optimal_ratio)
    # Camera goal in the base frame, then the base pose that puts the camera there: the base heading equals the
    # camera-frame goal heading (camera yaw = base yaw + mount yaw), the position is T_b − R(heading)·t_c.
    gx, gy = rotate(mount.yaw, tx, ty)
    ox, oy = rotate(heading, mount.x, mount.y)
    gx, gy = gx + mount.x - ox, gy + mount.y - oy
    center_turn = _exact_centring_turn(obs, mount) if center else 0.0
    turn1 = wrap_angle(math.atan2(gy, gx) - center_turn)
    return PathCommand(center_turn=center_turn, turn1=turn1, distance=math.hypot(gx, gy),
                       turn2=wrap_angle(heading - center_turn - turn1), method="exact")


def _sign(value: float) -> float:
    return float((value > 0) - (value < 0))


def _plan_paper(obs: PoiObservation, optimal_ratio: float, center: bool) -> PathCommand:
    """Equations (1)-(7) of the paper with geometry.md's minimal fixes (the square root of (2) is kept).

    R is the camera (taken to be the rotation center), C the facade point on the optical axis, P the POI, B its
    foot on the camera plane: PB = z-depth of P, CR = z-depth of the image centre, ∠EPB = ∠TPA the unsigned angle
    between the facade normal and the reversed optical axis. The cases only set turn directions: the side of the POI
    (bearing sign) times the signed triangle angles. The paper's closing sentence on the sign of θ_t1 per case is
    not used: on random scenes it holds for cases 3-4, only mostly (70%) for 5-6, and is reversed for cases 1-2 as
    its Fig. 3 defines them.
    """
    if obs.center_z_depth is None:
        raise ValueError("the paper method needs center_z_depth (z-depth at the image center), got None")
    ratio = _check_optimal_ratio(optimal_ratio)
    pb, cr = obs.z_depth, obs.center_z_depth
    nx, ny = facing_normal(obs)
    tilt = math.atan2(abs(ny), -nx)  # ∠EPB = ∠TPA
    if tilt >= math.pi / 2:
        raise ValueError(f"facade normal is {math.degrees(tilt):.1f}° from the reversed optical axis: the paper's "
                         "construction needs a facade facing the camera plane (< 90°)")
    if tilt < PAPER_MIN_TILT_RAD:
        raise ValueError("facade is fronto-parallel: the paper's equations (1)-(3) divide by tan∠EPB = 0 "
                         "(use the exact method)")
    # Side of the POI from the pixel column; for a POI exactly on the centre column, the side consistent with
    # the case (PB vs CR) and the way the normal leans.
    side = _sign(obs.bearing) or (_sign(ny) if pb > cr else -_sign(ny))
    pb_minus_cr = pb - cr
    interior_pcr = math.pi / 2 + _sign(pb_minus_cr) * tilt  # (1): ∠PCR as the triangle's interior angle at C
    theta_r = side * abs(math.atan((cr - pb) * math.tan(interior_pcr) / pb))
    rb = abs(pb_minus_cr) / math.tan(tilt)  # (3) with |PB − CR|
    prb = math.atan2(pb, rb)
    pr = math.hypot(pb, pb_minus_cr / math.tan(tilt))  # (2)
    pt = pr * math.sqrt(obs.height_ratio / ratio)  # (2), square root kept as printed
    rpt = math.pi / 2 - prb + (tilt if pb > cr else -tilt)  # (4) cases 1-2, (5) signed for cases 3-6
    prt = math.atan2(pt * math.sin(rpt), pr - pt * math.cos(rpt))  # (6) with atan2
    theta_t1 = side * (math.pi / 2 - prb + prt)  # (7), from the optical axis of this observation
    distance = math.sqrt(max(0.0, pr * pr + pt * pt - 2.0 * pr * pt * math.cos(rpt)))  # (7), law of cosines
    theta_t2 = -side * (rpt + prt)
    center_turn = theta_r if center else 0.0
    # Executed after the centring turn, the path's first turn is relative to the new heading (geometry.md step 8).
    return PathCommand(center_turn=center_turn, turn1=wrap_angle(theta_t1 - center_turn), distance=distance,
                       turn2=wrap_angle(theta_t2), method="paper")


def plan_path(obs: PoiObservation, optimal_ratio: float, mount: CameraMount = CameraMount(),
              method: Method = "exact", center: bool = True) -> PathCommand:
    """The turn / drive / turn command from the base's current pose to the optimal viewpoint.

    center=True: first turn the base by center_turn so the POI lies on the optical axis, then turn1 (relative to
    the heading after centring), drive, turn2. center=False: center_turn is 0 and the path starts from the current
    pose. The `paper` method ignores `mount` (see the module docstring).
    """
    if method == "exact":
        return _plan_exact(obs, optimal_ratio, mount, center)
    if method == "paper":
        return _plan_paper(obs, optimal_ratio, center)
    raise ValueError(f"unknown planning method {method!r}; expected one of {', '.join(METHODS)}")
