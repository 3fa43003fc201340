"""The agent: LOST → SEARCH → CENTRALIZE → PLAN → EXECUTE → VERIFY → DONE, FAILED reachable from every state.

An enum of states and one handler per state that returns the next one, over one typed context. Every transition
is an event in the run log, and every way out — success, failure, exception, Ctrl-C, SIGTERM, SIGHUP — passes
through a safe stop of the base (`run()`'s `finally`), which is the log's last event.
"""

from __future__ import annotations

import enum
import math
import traceback
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from agent.kernel import interrupts
from agent.config import PlannerConfig, RobotConfig
from agent.executor import ExecutionFault, ExecutionReport, Executor
from agent.geometry import (CameraMount, PathCommand, PoiObservation, bearing_from_column, camera_goal,
                            facing_normal, plan_path)
from agent.kernel.poses import compose, wrap_angle
from agent.perception.matching import PoiMatch
from agent.perception.geometric import LEG_CUES, two_view_depth
from agent.perception.pipeline import Perception, PoiSpec, Sighting
from agent.perception.text_normalize import text_similarity
from agent.kernel.run_log import RunLog
from agent.kernel.interfaces import Camera, DifferentialBase, Frame


class State(enum.Enum):
    LOST = "lost"
    SEARCH = "search"
    CENTRALIZE = "centralize"
    PLAN = "plan"
    EXECUTE = "execute"
    VERIFY = "verify"
    DONE = "done"
    FAILED = "failed"


TERMINAL = (State.DONE, State.FAILED)
MAX_PEEKS = 2                             # straight looks at off-centre candidates per search turn
PEEK_MIN_BEARING_RAD = math.radians(12)   # nearer the centre a straight look shows nothing new
MIN_LINE_OF_SIGHT_LEG_M = 1.0             # a shorter drive along the line of sight measures no better
MIN_MEASURING_LEG_M = 0.3                 # a sign nearer its viewpoint than this: the height ratio closes the rest
MAX_MEASURED_SIGMA_REL = 0.15             # a leg that measured the depth worse than this leaves the ground's scale
MEASURED_CUE = "measuring leg"


@dataclass(frozen=True)
class AgentOptions:
    """Switches for the benchmark's ablations and the paper-faithful baseline. `refine`: our closed-loop
    additions the paper does not have — a closer look at the best candidate when a full search turn found no
    match, and re-planning when VERIFY rejects the final view."""

    centralize: bool = True
    rotate: bool = True
    translate: bool = True
    refine: bool = True


@dataclass(frozen=True)
class Snapshot:
    """A frame and what perception made of it, kept for the run's annotated images."""

    label: str
    frame: Frame
    sighting: Sighting


@dataclass
class AgentContext:
    """Everything the handlers share. Hardware and services first, then what the run learns as it goes."""

    cfg: RobotConfig
    camera: Camera
    base: DifferentialBase
    executor: Executor
    perception: Perception
    pois: dict[str, PoiSpec]
    log: RunLog
    target: str | None = None
    map_poses: dict[str, tuple[float, float, float]] = field(default_factory=dict)  # sign x, y, outward yaw
    prior_pose: tuple[float, float, float] | None = None  # the (untrusted) pose belief, to pick the nearest POI
    options: AgentOptions = field(default_factory=AgentOptions)
    on_snapshot: Callable[[Snapshot], None] | None = None
    # what the run learns
    state: State = State.LOST
    states: list[str] = field(default_factory=list)
    sighting: Sighting | None = None
    search_steps: int = 0
    searches: int = 0
    approaches: int = 0
    thorough: bool = False  # every observation detects at every scale over the whole frame
    line_of_sight_driven: bool = False  # once per run, for a doubtful normal
    scale_leg_decided: bool = False  # once per run, for a ground-only or disputed scale: a leg, or none needed
    measuring_legs: int = 0  # driven
    sign_size: float | None = None  # z-depth x height ratio of the target, from the measuring leg (scale-free)
    normal_change_rad: float | None = None  # how far the facade normal moved over the last centring turn
    lost_after_centring: int = 0
    last_frame: Frame | None = None
    replans: int = 0
    center_turn: float = 0.0
    plan: PathCommand | None = None
    commands: list[dict[str, Any]] = field(default_factory=list)
    executions: list[ExecutionReport] = field(default_factory=list)
    reason: str = ""
    relocalised_pose: tuple[float, float, float] | None = None
    remaining_error: tuple[float, float] | None = None  # m, deg to the viewpoint, by the last VERIFY's own look

    @property
    def mount(self) -> CameraMount:
        return CameraMount.from_config(self.cfg.camera.mount)

    @property
    def poi(self) -> PoiSpec:
        assert self.target is not None
        return self.pois[self.target]


class Agent:
    """Runs the state machine to a terminal state. Construct with a context; call `run()` once."""

    MAX_SEARCHES = 3  # SEARCH entries per run: the first and two after losing the POI

    def __init__(self, ctx: AgentContext) -> None:
        self.ctx = ctx
        self._handlers: dict[State, Callable[[], State]] = {
            State.LOST: self.on_lost, State.SEARCH: self.on_search, State.CENTRALIZE: self.on_centralize,
            State.PLAN: self.on_plan, State.EXECUTE: self.on_execute, State.VERIFY: self.on_verify,
        }

    # --- the loop -------------------------------------------------------------------------------------------------

    def run(self) -> AgentContext:
        """Run to DONE or FAILED. Every way out commands the base to zero and logs `safe_stop` (or
        `safe_stop_failed` with the reason) last. An error ends the run FAILED, logged with its traceback; only an
        interrupt (Ctrl-C, SIGTERM, SIGHUP) propagates, after the stop."""
        ctx = self.ctx
        ctx.states.append(ctx.state.value)
        ctx.log.event("state", f"[{ctx.state.name}]", state=ctx.state.value)
        try:
            while ctx.state not in TERMINAL:
                self._go(self._handlers[ctx.state]())
        except ExecutionFault as fault:
            self._fail(f"execution fault ({fault.kind}): {fault}")
        except KeyboardInterrupt as interrupt:
            self._fail(str(interrupt) or "interrupted by the user")
            raise
        except Exception as exc:  # a device error or a bug: still FAILED with the base stopped, never a traceback
            ctx.log.event("error", traceback=traceback.format_exc())
            self._fail(f"{type(exc).__name__}: {exc}")
        finally:
            self._safe_stop()
        return ctx

    def _safe_stop(self) -> None:
        ctx = self.ctx
        with interrupts.deferred():
            try:
                ctx.base.stop()
            except Exception as exc:  # the link itself may be what failed: say so, never raise from here
                ctx.log.event("safe_stop_failed", f"could not command the base to zero: {exc}",
                              outcome=ctx.state.value, reason=str(exc))
            else:
                ctx.log.event("safe_stop", base="commanded to zero", outcome=ctx.state.value, reason=ctx.reason)

    def _go(self, nxt: State) -> None:
        ctx = self.ctx
        ctx.log.event("transition", f"[{ctx.state.name} -> {nxt.name}]" + (f" {ctx.reason}" if
                      nxt is State.FAILED else ""), source=ctx.state.value, target=nxt.value)
        ctx.state = nxt
        ctx.states.append(nxt.value)

    def _fail(self, reason: str) -> None:
        if self.ctx.state not in TERMINAL:
            self.ctx.reason = reason
            self._go(State.FAILED)

    def _failed(self, reason: str) -> State:
        self.ctx.reason = reason
        return State.FAILED

    def _plan(self, obs: PoiObservation, *, center: bool, along_line_of_sight: bool = False) -> PathCommand:
        return plan_command(obs, self.ctx.cfg.planner, self.ctx.mount, center=center,
                            along_line_of_sight=along_line_of_sight)

    def _unplannable(self, reason: str) -> State:
        """A measurement the planner refuses (e.g. an edge-on normal): with refinement, look again, bounded."""
        ctx = self.ctx
        if not ctx.options.refine or ctx.replans >= ctx.cfg.agent.max_replans:
            return self._failed(reason)
        ctx.replans += 1
        ctx.log.event("replan", f"  {reason}; looking again ({ctx.replans}/{ctx.cfg.agent.max_replans})")
        return State.SEARCH

    def _observe(self, label: str | None = None) -> Sighting:
        ctx = self.ctx
        frame = ctx.last_frame = ctx.camera.read()
        sighting = ctx.perception.observe(frame, ctx.poi, thorough=ctx.thorough)
        ctx.sighting = sighting
        self._apply_measured_scale()
        measured = ctx.sighting.observation if ctx.sighting.scale_cue == MEASURED_CUE else None
        ctx.log.event("observation", poi=ctx.target, thorough=ctx.thorough, found=sighting.found,
                      reason=sighting.reason, score=sighting.match.score if sighting.match else None,
                      text=sighting.match.text if sighting.match else None,
                      observation=observation_dict(sighting.observation), confidence=sighting.confidence,
                      normal_confidence=sighting.normal_confidence, scale_cue=sighting.scale_cue,
                      measured_z_depth_m=measured.z_depth if measured else None, timings_ms=sighting.timings_ms)
        if label and ctx.on_snapshot is not None:
            ctx.on_snapshot(Snapshot(label, frame, ctx.sighting))
        return ctx.sighting

    def _rotate(self, angle_rad: float, why: str) -> None:
        ctx = self.ctx
        report = ctx.executor.rotate(angle_rad)
        ctx.log.event("motion", f"  rotate {math.degrees(angle_rad):+.0f}° ({why})", primitive=report.as_dict())

    # --- handlers -------------------------------------------------------------------------------------------------

    def on_lost(self) -> State:
        ctx = self.ctx
        if ctx.target is None:
            ctx.target = self._nearest_poi()
            if ctx.target is None:
                return self._failed("no target POI: name one (--poi), or give the POIs map poses and a pose prior")
            ctx.log.event("target", f"  target: {ctx.target} (nearest known POI)", poi=ctx.target)
        elif ctx.target not in ctx.pois:
            known = ", ".join(sorted(ctx.pois)) or "none"
            return self._failed(f"unknown POI {ctx.target!r}; known POIs: {known}")
        else:
            ctx.log.event("target", f"  target: {ctx.target}", poi=ctx.target)
        return State.SEARCH

    def _nearest_poi(self) -> str | None:
        ctx = self.ctx
        if ctx.prior_pose is None:
            return None
        x, y, _ = ctx.prior_pose
        placed = [(math.hypot(px - x, py - y), name) for name, (px, py, _) in ctx.map_poses.items()
                  if name in ctx.pois]
        return min(placed)[1] if placed else None

    def on_search(self) -> State:
        ctx = self.ctx
        ctx.searches += 1
        if ctx.searches > self.MAX_SEARCHES:
            return self._failed(f"lost sight of {ctx.target} {self.MAX_SEARCHES} times")
        step = math.radians(ctx.cfg.agent.search_step_deg)
        max_steps = int(math.ceil(2 * math.pi / step - 1e-9))
        best: _Candidate | None = None
        peeks = 0
        for i in range(max_steps):
            sighting = self._observe("start" if ctx.search_steps == 0 and ctx.searches == 1 else None)
            candidate = self._candidate(sighting)
            # A promising candidate off to the side may be cut by the image border: look at it straight once.
            if (not sighting.found and candidate is not None and ctx.options.refine and peeks < MAX_PEEKS
                    and abs(self._relative(candidate)) > PEEK_MIN_BEARING_RAD):
                peeks += 1
                self._rotate(self._relative(candidate), f"a straight look at {candidate.text!r}")
                sighting = self._observe()
                candidate = self._candidate(sighting) or candidate
            if sighting.found:
                ctx.log.event("found", f"  found {ctx.target} ({sighting.match.text!r}, score "
                                       f"{sighting.match.score:.2f})", steps=i)
                return State.CENTRALIZE
            if candidate is not None and (best is None or candidate.score > best.score):
                best = candidate
            if i < max_steps - 1:
                ctx.search_steps += 1
                self._rotate(step, f"searching, {sighting.reason}")
        if ctx.options.refine and ctx.cfg.agent.thorough_search and not ctx.thorough:
            ctx.thorough = True
            ctx.searches -= 1  # a second look is not a loss of sight
            ctx.log.event("thorough", f"  {ctx.target} not found in a full turn: turning again, detecting at every "
                                      "scale over the whole frame")
            return State.SEARCH
        if best is not None and ctx.options.refine and ctx.approaches < ctx.cfg.agent.max_approaches:
            self._approach(best)
            return State.SEARCH
        return self._failed(f"{ctx.target} not found after a full turn ({max_steps} views)")

    def _relative(self, candidate: "_Candidate") -> float:
        return wrap_angle(candidate.heading_rad - self.ctx.executor.odometry.total_yaw_rad)

    def _candidate(self, sighting: Sighting) -> "_Candidate | None":
        """The view's best unaccepted candidate, if it is worth a closer look, with the heading it lies in. Text
        that reads closer to another known POI than to the target is that POI's sign ("LOTTERIA" while looking
        for Lotte Tour): no candidate."""
        ctx = self.ctx
        top = self._promising(sighting)
        if top is None:
            return None
        intr = ctx.last_frame.intrinsics
        bearing = bearing_from_column(float(np.mean(top.box.quad[:, 0])), intr.fx, intr.cx)
        return _Candidate(top.text, top.score, ctx.executor.odometry.total_yaw_rad + bearing,
                          ctx.perception.candidate_range_m(ctx.last_frame, top))

    def _promising(self, sighting: Sighting) -> PoiMatch | None:
        """The best unaccepted box scoring at least approach_min_score that does not read as another POI."""
        if sighting.found:
            return None
        return next((m for m in sighting.candidates if m.score >= self.ctx.cfg.agent.approach_min_score
                     and not self._reads_as_other_poi(m.text)), None)

    def _reads_as_other_poi(self, text: str) -> bool:
        own = text_similarity(text, self.ctx.poi.text)
        return any(text_similarity(text, spec.text) > own for name, spec in self.ctx.pois.items()
                   if name != self.ctx.target)

    def _approach(self, cand: "_Candidate") -> None:
        """Face the best candidate and go where it could be read: its own viewpoint, planned from a fresh look as if
        it were the sign, or else straight towards it, stopping short of it. A doubtful facade normal gets the
        straight look, but not on the last approach allowed: a sign read at a grazing angle stays as oblique
        however near the robot drives, and its doubtful normal is then the only way round to its front."""
        ctx, agent_cfg = self.ctx, self.ctx.cfg.agent
        ctx.approaches += 1
        ctx.searches -= 1  # a closer look is not a loss of sight
        ctx.log.event("approach", f"  no match in a full turn: approaching {cand.text!r} (score {cand.score:.2f}"
                      + (f", {cand.range_m:.1f} m away)" if cand.range_m else ")"), candidate=cand.text,
                      score=cand.score, range_m=cand.range_m)
        self._rotate(self._relative(cand), "face the candidate")
        sighting = self._observe()
        if sighting.found:  # the fresh look read it: SEARCH starts from here and sees it again
            return
        closer = agent_cfg.approach_step_m
        if cand.range_m is not None:
            closer = min(closer, cand.range_m - agent_cfg.approach_standoff_m)
        last = ctx.approaches >= agent_cfg.max_approaches
        cmd = self._candidate_plan(sighting, straight_look=not last and closer >= MIN_LINE_OF_SIGHT_LEG_M)
        if cmd is not None:
            report = ctx.executor.execute(cmd, include_center=False)
            ctx.executions.append(report)
            ctx.log.event("motion", f"  to the candidate's viewpoint: {cmd.describe()}", command=cmd.as_dict(),
                          report=report.as_dict())
            return
        if closer > 0:
            report = ctx.executor.drive(closer)
            ctx.log.event("motion", f"  drive {closer:.1f} m (closer look)", primitive=report.as_dict())

    def _candidate_plan(self, sighting: Sighting, straight_look: bool) -> PathCommand | None:
        """The path to the viewpoint of the view's best candidate; None when it has none, it cannot be measured or
        planned, or its facade normal is doubtful and a `straight_look` at it is possible: a viewpoint planned from
        a badly wrong normal (a sign half hidden by a tree, fitted 78° off) drives along or into the facade, while
        the closer look reads it. Without one (within the standoff, the last approach) a doubtful normal is all
        there is."""
        candidate = self._promising(sighting)
        if candidate is None:
            return None
        measured = self.ctx.perception.measure_candidate(self.ctx.last_frame, candidate, self.ctx.poi)
        if measured is None:
            return None
        doubt = self._normal_doubt(measured.normal_confidence, measured.observation)
        if doubt and straight_look:
            self.ctx.log.event("candidate_doubtful", f"  the candidate's {doubt}: a straight closer look instead")
            return None
        try:
            return self._plan(measured.observation, center=False)
        except ValueError:
            return None

    def on_centralize(self) -> State:
        ctx = self.ctx
        ctx.normal_change_rad = None
        obs = ctx.sighting.observation
        if obs is None:
            return self._failed(f"{ctx.target} matched but could not be measured: {ctx.sighting.reason}")
        try:
            turn = self._plan(obs, center=True).center_turn
        except ValueError as exc:
            return self._unplannable(f"cannot centre on {ctx.target} from this view: {exc}")
        tolerance = math.radians(ctx.cfg.planner.center_tolerance_deg)
        # Once centring has lost the POI (seen at the edge, not matched at the center), plan from the off-centre
        # view instead of turning back and forth: the exact planner does not need a centred POI.
        skip = ("centring skipped" if not ctx.options.centralize else
                "centring skipped: the POI was lost after centring before" if ctx.lost_after_centring else None)
        if skip or abs(turn) < tolerance:
            ctx.center_turn = 0.0
            ctx.log.event("centred", "  " + (skip or "POI is in center"), center_turn_deg=math.degrees(turn))
            return State.PLAN
        self._rotate(turn, "POI centralization")
        ctx.center_turn = turn
        if not self._observe("centred").found:
            ctx.lost_after_centring += 1
            ctx.log.event("lost_after_centring", f"  lost {ctx.target} after centring: {ctx.sighting.reason}")
            return State.SEARCH
        # A fit to the same facade from the same place must repeat, turned by the turn (a normal network's
        # per-image error need not)
        if ctx.sighting.observation is not None and ctx.sighting.normal_method == "fit":
            ctx.normal_change_rad = _normal_change_rad(obs, ctx.sighting.observation, turn)
        return State.PLAN

    def on_plan(self) -> State:
        ctx = self.ctx
        obs = ctx.sighting.observation
        if obs is None:
            return self._failed(f"{ctx.target} could not be measured: {ctx.sighting.reason}")
        if ctx.sighting.scale_cue in LEG_CUES and not ctx.scale_leg_decided:
            leg = self._measuring_leg_m(obs)
            if leg is not None:
                return self._measuring_leg(obs, leg)
        doubt = self._doubtful_normal()
        try:
            cmd = self._plan(obs, center=False)
            if doubt:
                leg = self._plan(obs, center=False, along_line_of_sight=True)
                if leg.distance >= MIN_LINE_OF_SIGHT_LEG_M:
                    ctx.line_of_sight_driven = True
                    ctx.log.event("doubtful_normal", f"  {doubt}: along the line of sight first, "
                                  f"then measured again (instead of: {cmd.describe()})")
                    cmd = leg
        except ValueError as exc:
            return self._unplannable(f"cannot plan from this view: {exc}")
        cmd = _ablate(cmd, ctx.options, ctx.center_turn)
        ctx.plan = cmd
        entry = cmd.as_dict()
        ctx.commands.append(entry)
        ctx.log.event("plan", "  " + entry["text"], command=entry, method=ctx.cfg.planner.method)
        return State.EXECUTE

    def _measuring_leg_m(self, obs: PoiObservation) -> float | None:
        """How far to drive toward the sign to measure its scale (None: no leg). Never nearer than the optimal
        viewpoint as the height ratio predicts it (Z_opt = Z λ / λ_opt, with the ground's Z or a dispute's nearer one,
        which err near rather than far), nor longer than `agent.parallax_leg_m` or `executor.max_drive_m`."""
        ctx = self.ctx
        room = obs.z_depth * (1.0 - obs.height_ratio / ctx.cfg.planner.optimal_ratio)
        leg = min(ctx.cfg.agent.parallax_leg_m, room, ctx.cfg.executor.max_drive_m or math.inf)
        ctx.scale_leg_decided = True
        if leg < MIN_MEASURING_LEG_M:
            ctx.log.event("measuring_leg_skipped", "  scale unsettled (ground only or disputed), but the sign is "
                          "about at its viewpoint's distance: no measuring leg", room_m=room)
            return None
        return leg

    def _measuring_leg(self, obs: PoiObservation, leg_m: float) -> State:
        """PLAN's measuring step: drive `leg_m` straight at the (centred) sign, look again, and take its depth from
        how much it grew (Z = d h2 / (h2 - h1)); the scale then holds for the rest of the run."""
        ctx = self.ctx
        ctx.measuring_legs += 1
        details = ctx.sighting.details
        scale = (f"board ({details['z_board_m']:.1f} m) and ground ({details['z_ground_m']:.1f} m) disagree"
                 if details.get("scale_disputed") else f"scale from the ground line only ({obs.z_depth:.1f} m)")
        ctx.log.event("measuring_leg", f"  {scale}: measuring it over a {leg_m:.2f} m drive toward {ctx.target}",
                      distance_m=leg_m, z_ground_m=details.get("z_ground_m"), z_board_m=details.get("z_board_m"))
        report = ctx.executor.drive(leg_m)
        ctx.log.event("motion", f"  drive {report.achieved:.2f} m (measuring leg)", primitive=report.as_dict())
        sighting = self._observe("measured")
        if not sighting.found or sighting.observation is None:
            ctx.log.event("lost_after_measuring", f"  lost {ctx.target} after the measuring leg: {sighting.reason}")
            return State.SEARCH
        rows = ctx.last_frame.intrinsics.height
        # the camera moves along its optical axis by the drive times the cosine of its yaw on the base
        along_axis = report.achieved * math.cos(ctx.mount.yaw)
        try:
            depth = two_view_depth(along_axis, obs.height_ratio * rows, sighting.observation.height_ratio * rows)
        except ValueError as exc:  # the sign did not grow: a misread scale, or not the sign we drove at
            return self._failed(f"{ctx.target}: {exc}")
        if depth.sigma_after_m > MAX_MEASURED_SIGMA_REL * depth.z_after_m:  # a far sign grows too little to tell
            ctx.log.event("scale_unmeasured", f"  measuring leg inconclusive: {depth.z_after_m:.1f} ± "
                          f"{depth.sigma_after_m:.1f} m; planning from the unsettled scale, which errs near",
                          z_m=depth.z_after_m, sigma_m=depth.sigma_after_m)
            return State.CENTRALIZE
        ctx.sign_size = depth.z_after_m * sighting.observation.height_ratio
        ctx.log.event("scale_measured", f"  measured: {ctx.target} is {depth.z_after_m:.2f} m away "
                      f"(± {depth.sigma_after_m:.2f}; the ground line said {sighting.observation.z_depth:.2f} m)",
                      z_m=depth.z_after_m, sigma_m=depth.sigma_after_m, sign_size=ctx.sign_size)
        self._apply_measured_scale()
        return State.CENTRALIZE

    def _apply_measured_scale(self) -> None:
        """Once a measuring leg has scaled the sign, every later ground-only look takes its depth from its height
        ratio instead (Z = sign size / λ): the final approach closes on the height ratio."""
        ctx = self.ctx
        sighting = ctx.sighting
        if ctx.sign_size is None or sighting is None or sighting.scale_cue not in LEG_CUES:
            return
        ctx.sighting = replace(sighting, observation=with_measured_scale(sighting.observation, ctx.sign_size),
                               scale_cue=MEASURED_CUE)

    def _doubtful_normal(self) -> str | None:
        """Why the facade normal of the current sighting is too doubtful to plan a far viewpoint from (None when
        it is not, or refinement is off, or the line of sight has already been driven once)."""
        ctx = self.ctx
        if not ctx.options.refine or ctx.line_of_sight_driven:
            return None
        return self._normal_doubt(ctx.sighting.normal_confidence, ctx.sighting.observation, ctx.normal_change_rad)

    def _normal_doubt(self, confidence: float | None, obs: PoiObservation, change_rad: float | None = None
                      ) -> str | None:
        """Why a measured facade normal is doubtful: a fit of low confidence, one that moved over the centring
        turn, or one that says the sign was read more obliquely than any text is read. None when it is not."""
        agent_cfg = self.ctx.cfg.agent
        if confidence is not None and confidence < agent_cfg.doubtful_normal_confidence:
            return (f"facade normal doubtful (fit confidence {confidence:.2f} < "
                    f"{agent_cfg.doubtful_normal_confidence:.2f})")
        if change_rad is not None and change_rad > math.radians(agent_cfg.doubtful_normal_change_deg):
            return f"facade normal doubtful (it moved {math.degrees(change_rad):.0f}° over the centring turn)"
        try:
            off_normal = abs(_off_normal_rad(obs))
        except ValueError:
            off_normal = math.pi / 2
        if off_normal > math.radians(agent_cfg.doubtful_normal_view_angle_deg):  # no text that oblique is read
            return f"facade normal doubtful (it says the sign was read {math.degrees(off_normal):.0f}° off its normal)"
        return None

    def on_execute(self) -> State:
        ctx = self.ctx
        report = ctx.executor.execute(ctx.plan, include_center=False)
        ctx.executions.append(report)
        ctx.log.event("executed", "  executed: " + ", ".join(
            f"{p.kind} {p.achieved:+.2f} (residual {p.residual:+.3f})" for p in report.primitives),
            report=report.as_dict())
        return State.VERIFY

    def on_verify(self) -> State:
        """DONE needs a matched final view whose own estimate of the way left is within `done_tolerance_*`. The
        view checks (centred, height ratio, normal) ask for a re-plan while re-plans remain; once they run out, a
        view the estimate puts within tolerance is DONE all the same (it is there by the agent's own judgement),
        and any other is FAILED."""
        ctx = self.ctx
        sighting = self._observe("final")
        agent_cfg = ctx.cfg.agent
        problems = self._view_problems(sighting)
        remaining = ctx.remaining_error = remaining_error(sighting.observation, ctx.cfg.planner.optimal_ratio) \
            if sighting.found and sighting.observation is not None else None
        within = remaining is not None and remaining[0] <= agent_cfg.done_tolerance_m \
            and remaining[1] <= agent_cfg.done_tolerance_deg
        if remaining is not None and not within:
            problems.append(f"this view puts the viewpoint {remaining[0]:.2f} m and {remaining[1]:.0f}° away "
                            f"(DONE needs {agent_cfg.done_tolerance_m:g} m and {agent_cfg.done_tolerance_deg:g}°)")
        out_of_replans = not ctx.options.refine or ctx.replans >= agent_cfg.max_replans
        estimate = {"remaining_m": remaining[0], "remaining_deg": remaining[1]} if remaining else {}
        if within and (not problems or out_of_replans):
            ctx.relocalised_pose = self._relocalise(sighting.observation)
            ctx.log.event("verified", f"  view verified: score {sighting.match.score:.2f}, about {remaining[0]:.2f} m "
                          f"and {remaining[1]:.0f}° from the viewpoint"
                          + (" (checks not met: " + "; ".join(problems) + ")" if problems else ""),
                          relocalised_pose=ctx.relocalised_pose, problems=problems, **estimate)
            return State.DONE
        if out_of_replans:
            ctx.log.event("unverified", "  view not verified: " + "; ".join(problems), problems=problems,
                          **estimate)
            if sighting.found and sighting.observation is not None:
                ctx.relocalised_pose = self._relocalise(sighting.observation)
            return self._failed("view not verified after "
                                f"{ctx.replans} re-plan(s): " + "; ".join(problems))
        ctx.replans += 1
        ctx.log.event("replan", f"  re-planning ({ctx.replans}/{agent_cfg.max_replans}): " + "; ".join(problems))
        if not sighting.found:
            ctx.searches = 0
            return State.SEARCH
        ctx.center_turn = 0.0
        return State.CENTRALIZE

    def _view_problems(self, sighting: Sighting) -> list[str]:
        ctx = self.ctx
        if not sighting.found or sighting.observation is None:
            return [f"{ctx.target} not matched ({sighting.reason})"]
        obs, agent_cfg, problems = sighting.observation, ctx.cfg.agent, []
        if abs(obs.bearing) > math.radians(agent_cfg.verify_center_tolerance_deg):
            problems.append(f"off centre by {math.degrees(obs.bearing):+.1f}°")
        ratio = obs.height_ratio / ctx.cfg.planner.optimal_ratio
        if abs(ratio - 1.0) > agent_cfg.verify_ratio_tolerance:
            problems.append(f"height ratio {obs.height_ratio:.3f} vs optimal {ctx.cfg.planner.optimal_ratio:.3f}")
        try:
            off_normal = _off_normal_rad(obs)
        except ValueError as exc:  # the facade measured edge-on
            problems.append(str(exc))
        else:
            if abs(off_normal) > math.radians(agent_cfg.verify_normal_tolerance_deg):
                problems.append(f"viewing the sign {math.degrees(off_normal):+.1f}° off its normal")
        return problems

    def _relocalise(self, obs: PoiObservation) -> tuple[float, float, float] | None:
        """The base's map pose from the sign's map pose and how the camera sees it now."""
        if self.ctx.target not in self.ctx.map_poses:
            return None
        sx, sy, outward = self.ctx.map_poses[self.ctx.target]
        try:
            nx, ny = facing_normal(obs)
        except ValueError:  # an edge-on facade: which way it faces, and so the robot's yaw, is unknown
            return None
        cam_yaw = wrap_angle(outward - math.atan2(ny, nx))  # the normal seen in the camera is the map's outward one
        px, py = obs.poi_xy
        cam_x, cam_y, _ = compose((sx, sy, cam_yaw), (-px, -py, 0.0))
        m = self.ctx.mount
        bx, by, _ = compose((cam_x, cam_y, cam_yaw - m.yaw), (-m.x, -m.y, 0.0))
        return bx, by, wrap_angle(cam_yaw - m.yaw)


@dataclass(frozen=True)
class _Candidate:
    """An unaccepted text box worth a closer look: what it read, its score, the odometry heading it lies in."""

    text: str
    score: float
    heading_rad: float
    range_m: float | None


def remaining_error(obs: PoiObservation, optimal_ratio: float) -> tuple[float, float] | None:
    """How far (m) and how much turned (deg) the camera is from the viewpoint this one look puts it at, or None
    for a facade seen edge-on. Near the viewpoint it hardly depends on the depth's scale: there the standoff
    Z·λ/λ_opt is Z itself, so a wrong scale moves both ends of the way left alike."""
    try:
        (tx, ty), heading = camera_goal(obs, optimal_ratio)
    except ValueError:
        return None
    return math.hypot(tx, ty), abs(math.degrees(heading))


def with_measured_scale(obs: PoiObservation, sign_size: float) -> PoiObservation:
    """`obs` with its depths scaled to the measured sign size (z-depth x height ratio): a geometric source's depths
    are all in one unknown scale, so the centre's depth scales with the sign's."""
    z = sign_size / obs.height_ratio
    center = obs.center_z_depth * z / obs.z_depth if obs.center_z_depth is not None else None
    return replace(obs, z_depth=z, center_z_depth=center)


def plan_command(obs: PoiObservation, planner: PlannerConfig, mount: CameraMount, *, center: bool = False,
                 along_line_of_sight: bool = False) -> PathCommand:
    """The planner's command for one observation. `along_line_of_sight` keeps the viewpoint's distance but puts
    the viewpoint on the line of sight: PLAN's first leg when the facade normal is doubtful (a replay re-plans
    with this too)."""
    if along_line_of_sight:
        obs = replace(obs, normal=_facing_camera(obs))
    return plan_path(obs, planner.optimal_ratio, mount=mount, method=planner.method, center=center)


def _facing_camera(obs: PoiObservation) -> tuple[float, float]:
    """A normal pointing from the sign straight back at the camera: its viewpoint lies on the line of sight."""
    x, y = obs.poi_xy
    r = math.hypot(x, y)
    return -x / r, -y / r


def _normal_change_rad(before: PoiObservation, after: PoiObservation, turn_rad: float) -> float:
    """How far the facade normal moved between two looks `turn_rad` apart (0 to 90°: a normal has either sign)."""
    rotated = math.atan2(before.normal[1], before.normal[0]) - turn_rad
    change = abs(wrap_angle(math.atan2(after.normal[1], after.normal[0]) - rotated))
    return min(change, math.pi - change)


def _off_normal_rad(obs: PoiObservation) -> float:
    """Angle between the line of sight to the sign and its facade normal (0: straight in front of it)."""
    nx, ny = facing_normal(obs)
    return wrap_angle(math.atan2(-ny, -nx) - obs.bearing)


def _ablate(cmd: PathCommand, options: AgentOptions, center_turn: float) -> PathCommand:
    """Table 2's ablations: drop the turns (drive straight ahead) or the drive (turn only)."""
    turn1, distance, turn2 = cmd.turn1, cmd.distance, cmd.turn2
    if not options.rotate:
        turn1 = turn2 = 0.0
    if not options.translate:
        distance = 0.0
    return replace(cmd, center_turn=center_turn, turn1=turn1, distance=distance, turn2=turn2)


def observation_dict(obs: PoiObservation | None) -> dict[str, Any] | None:
    if obs is None:
        return None
    return {"bearing_deg": math.degrees(obs.bearing), "z_depth_m": obs.z_depth,
            "normal": list(obs.normal), "height_ratio": obs.height_ratio, "center_z_depth_m": obs.center_z_depth}
