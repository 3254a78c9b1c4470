"""The servo and the cell run in real time over LCM (hardware/diagrams.py builds them).

The servo is event driven: it waits on LCM, and each status it receives is answered by one command, computed from
that status and the latest accepted frame (the Simulator of the servo diagram only advances its clock to each
frame's exposure time, for the spot sensor's lost-spot policy). A message is checked before it reaches a
subscriber's state (hardware/messages.py): a malformed one is refused with one line and answered by a hold.
The run ends ``converged`` as soon as ||e|| <= convergence_ratio ||e(0)|| (simulate's criterion, scenario field),
with ``status_lost`` / ``image_lost`` when no good status / frame came for longer than its timeout, with
``spot_lost`` or ``joint_limit`` as in the simulated loop, with ``interrupted`` on Ctrl-C, each time after
publishing a hold (the last measured position); else at ``duration`` (of the cell's clock) with simulate's verdict.
The cell is a Simulator at real-time rate 1 whose LcmInterfaceSystem receives the commands.
"""

from __future__ import annotations

import dataclasses as dc
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from drake import lcmt_iiwa_command
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator

from ..config.run import RunConfig
from ..errors import ConfigError, ServoTermination
from ..simulate import SimulationResult, classify_outcome, final_pose_errors
from ..surfaces import make_surface
from ..systems import pose_to_vector
from .diagrams import CELL_STATUS_PERIOD, BuildLcmCell, BuildLcmServo, LcmServo
from .messages import CHANNELS, MessageError, check_image, decode

#: Holds published when a run ends (a status may still come and be answered by the arm's driver).
END_HOLDS = 3


@dataclass
class ServoSettings:
    """Timeouts (s) and options of ``ptp-drake servo``: see docs/hardware.md."""

    lcm_url: str = "udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4194304"
    suffix: str = ""
    status_timeout: float = 0.05
    #: The cell's status period: a command moves at most v_max x this from the measured position.
    status_period: float = 0.005
    #: None: 3 camera periods.
    image_timeout: float | None = None
    #: Longest wait for the first status and the first frame.
    wait: float = 10.0
    #: Cell time (s) after the first frame at which the run ends (None: the scenario's duration).
    duration: float | None = None
    record: Path | None = None

    def validate(self, period: float) -> ServoSettings:
        """ConfigError naming the option; fills image_timeout. Returns self."""
        for name in ("status_timeout", "status_period", "wait") + (
            ("image_timeout",) if self.image_timeout is not None else ()
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < 3600):
                raise ConfigError(f"--{name.replace('_', '-')}: must be in (0, 3600) s, got {v}")
        if self.duration is not None and not (0 < self.duration < 1e6):
            raise ConfigError(f"--duration: must be > 0 s, got {self.duration}")
        if self.image_timeout is None:
            self.image_timeout = 3.0 * period
        return self


class _Inbox:
    """The latest message of a channel as received (bytes, wall arrival time) and how many came."""

    def __init__(self, channel: str, recorder: _Recorder | None = None) -> None:
        self.channel, self.recorder = channel, recorder
        self.data: bytes | None = None
        self.count, self.wall, self.clock = 0, 0.0, 0.0

    def __call__(self, data: bytes) -> None:
        self.data, self.wall, self.clock = data, time.monotonic(), time.time()
        self.count += 1
        if self.recorder is not None:
            self.recorder.write(self.channel, data)


@dataclass
class _Rows:
    """Per command: cell time, e, twist, X_WC, pixels, measured q, commanded q, the utimes of the status and of
    the frame it used, its publication (time.time(), s) and whether it is the first command using that frame."""

    t: list = field(default_factory=list)
    e: list = field(default_factory=list)
    v: list = field(default_factory=list)
    X_WC: list = field(default_factory=list)
    pixels: list = field(default_factory=list)
    q: list = field(default_factory=list)
    q_cmd: list = field(default_factory=list)
    image_utime: list = field(default_factory=list)
    status_utime: list = field(default_factory=list)
    published: list = field(default_factory=list)
    #: Frame arrival (time.time(), s) to this command, for the first command using a frame; NaN for the others.
    latency: list = field(default_factory=list)


class ServoLoop:
    """One ``ptp-drake servo`` run (module docstring): build, wait for the first messages, serve, end with a hold."""

    def __init__(self, run: RunConfig, settings: ServoSettings, lcm: DrakeLcm | None = None):
        self.run, self.settings = run, settings.validate(run.scenario.period)
        self.lcm = lcm if lcm is not None else DrakeLcm(settings.lcm_url)
        self.sv: LcmServo = BuildLcmServo(run, self.lcm, suffix=settings.suffix, max_dt=settings.status_period)
        ch = self.sv.channels
        self.recorder = _Recorder(settings.record) if settings.record is not None else None
        self.status_in, self.image_in = _Inbox(ch["status"], self.recorder), _Inbox(ch["images"], self.recorder)
        self.lcm.Subscribe(ch["status"], self.status_in)
        self.lcm.Subscribe(ch["images"], self.image_in)
        self.sim = Simulator(self.sv.diagram)
        self.ctx = self.sim.get_mutable_context()
        d = self.sv.diagram
        self._ctx = {name: getattr(self.sv, name).GetMyMutableContextFromRoot(self.ctx) for name in (
            "command_publisher", "joint_command")}  # fmt: skip
        self.sv.joint_command.GetInputPort("hold").FixValue(self._ctx["joint_command"], [0.0])
        self.rows = _Rows()
        self.seen = {"status": 0, "images": 0}
        self.good_wall = {"status": 0.0, "images": 0.0}
        self.counts = {"statuses": 0, "frames": 0, "refused_statuses": 0, "refused_frames": 0, "holds": 0}
        self.refusals: set[str] = set()
        self.t0: int | None = None  # utime of the first accepted frame: the cell time origin
        self.frame_clock, self.frame_new = 0.0, False  # arrival (time.time()) of the frame in the diagram
        self.status_utime = 0
        self.e0: float | None = None
        self._port = {k: (d.GetSubsystemByName(s).GetOutputPort(p), d.GetSubsystemByName(s)) for k, (s, p) in {
            "e": ("features", "e"), "v": ("controller", "V_C"), "pixels": ("spot_sensor", "pixels"),
            "q": ("status_decoder", "q"), "q_cmd": ("joint_command", "q_command"),
            "image_utime": ("image_decoder", "utime"), "status_utime": ("status_decoder", "utime")}.items()}  # fmt: skip
        self._port = {k: (port, sys_.GetMyContextFromRoot(self.ctx)) for k, (port, sys_) in self._port.items()}

    # --- messages ---
    def _refuse(self, what: str, exc: MessageError) -> None:
        self.counts[f"refused_{what}"] += 1
        line = str(exc)
        if line not in self.refusals:  # one line per distinct fault, not one per message
            self.refusals.add(line)
            print(f"ptp-drake servo: {line}; holding the last measured position", file=sys.stderr)

    def _accept(self, what: str, before=None) -> bool:
        """Copy the newest message of ``what`` (status, images) into its subscriber, call ``before`` with it (False:
        refused), and let its decoder accept it."""
        sub, dec = (self.sv.status_subscriber, self.sv.status_decoder) if what == "status" else (
            self.sv.image_subscriber, self.sv.image_decoder)  # fmt: skip
        sub_ctx = sub.GetMyMutableContextFromRoot(self.ctx)
        sub.ExecuteForcedEvents(sub_ctx)
        kind = "statuses" if what == "status" else "frames"
        try:
            if before is not None:
                before(sub.get_output_port().Eval(sub_ctx))
            dec.ExecuteForcedEvents(dec.GetMyMutableContextFromRoot(self.ctx))
        except MessageError as exc:
            self._refuse(kind, exc)
            return False
        except RuntimeError as exc:  # pydrake may wrap the callback's exception
            if "message refused" not in str(exc) and "do not decode" not in str(exc):
                raise
            self._refuse(kind, MessageError(str(exc).splitlines()[-1]))
            return False
        return True

    def _advance(self, arr) -> None:
        """Before a frame reaches the decoder: its header checked, the clock advanced to the previous frame's
        index on the camera clock, where the spot sensor updates on the previous frame (detected once)."""
        sc = self.run.scenario
        check_image(arr, sc.intrinsics.width, sc.intrinsics.height, self.sv.channels["images"])
        utime = int(arr.images[0].header.utime)
        if self.t0 is None:
            self.t0 = utime
        t = round((utime - self.t0) * 1e-6 / sc.period) * sc.period
        if t > self.ctx.get_time():
            self.sim.AdvanceTo(t)  # the spot sensor's periodic updates (lost-spot policy), on the frames before

    def _accept_frame(self) -> bool:
        """Accept the newest frame and advance the clock to its exposure. False: refused."""
        if not self._accept("images", self._advance):
            return False
        self.frame_clock, self.frame_new = self.image_in.clock, True
        self.counts["frames"] += 1
        return True

    def _accept_status(self) -> bool:
        """Accept the newest status. False: refused."""
        if not self._accept("status"):
            return False
        self.status_utime = int(self._port["status_utime"][0].Eval(self._port["status_utime"][1])[0])
        self.counts["statuses"] += 1
        return True

    def publish(self, hold: bool) -> np.ndarray:
        """Update the joint command (a hold, or the servo's step), publish it; returns its joint positions."""
        c = self._ctx["joint_command"]
        self.sv.joint_command.GetInputPort("hold").FixValue(c, [1.0 if hold else 0.0])
        self.sv.joint_command.ExecuteForcedEvents(c)
        self.sv.command_publisher.ForcedPublish(self._ctx["command_publisher"])
        self.counts["holds"] += int(hold)
        if self.recorder is not None:  # as published (LCM's loopback may deliver the last ones after the end)
            msg = self.sv.joint_command.GetOutputPort("command").Eval(c)
            self.recorder.write(self.sv.channels["command"], msg.encode())
        return np.array(self.sv.joint_command.GetOutputPort("q_command").Eval(c))

    def _log(self) -> None:
        r, p = self.rows, self._port
        q = p["q"][0].Eval(p["q"][1])
        X = self.sv.arm.X_WC(q)
        r.t.append(max(0.0, (self.status_utime - (self.t0 or 0)) * 1e-6))
        r.X_WC.append(pose_to_vector(X.rotation().matrix(), X.translation()))
        now = time.time()
        r.published.append(now)
        r.status_utime.append(self.status_utime)
        r.latency.append(now - self.frame_clock if self.frame_new else np.nan)
        self.frame_new = False
        for key in ("e", "v", "pixels", "q", "q_cmd", "image_utime"):
            getattr(r, key).append(np.array(p[key][0].Eval(p[key][1])))

    # --- the loop ---
    def handle(self, waiting: bool, have: dict, now: float) -> bool:
        """A status came: accept the newest frame if a new one came, then the status, and answer it (a hold while
        ``waiting`` for the first messages or when the status is refused). True when the run reached its end."""
        if self.image_in.count != self.seen["images"]:
            self.seen["images"] = self.image_in.count
            if self._accept_frame():
                have["images"], self.good_wall["images"] = True, now
        self.seen["status"] = self.status_in.count
        good = self._accept_status()
        if good:
            have["status"], self.good_wall["status"] = True, now
        if waiting:
            if have["status"]:  # a hold needs a measured position: nothing is published before one
                self.publish(hold=True)
            return False
        self.publish(hold=not good)
        if not good:
            return False
        self._log()
        return self.rows.t[-1] >= self.duration or self._converged()

    def wait_first(self, have: dict) -> None:
        """Until a good status and a good frame came (answering statuses with holds); ServoTermination on timeout."""
        deadline = time.monotonic() + self.settings.wait
        while not all(have.values()):
            if time.monotonic() > deadline:
                missing = "status" if not have["status"] else "images"
                reason = "status_lost" if missing == "status" else "image_lost"
                raise ServoTermination(
                    reason, f"no good message on {self.sv.channels[missing]} within {self.settings.wait:g} s (--wait)"
                )
            self.lcm.HandleSubscriptions(10)
            if self.status_in.count != self.seen["status"]:
                self.handle(True, have, time.monotonic())
        now = time.monotonic()
        self.good_wall = {"status": now, "images": now}

    def step(self, have: dict) -> bool:
        """Handle what came (frames are taken with the next status); answer a new status. False at the end."""
        self.lcm.HandleSubscriptions(1)
        now = time.monotonic()
        if self.status_in.count != self.seen["status"] and self.handle(False, have, now):
            return False
        for key, reason, timeout in (
            ("status", "status_lost", self.settings.status_timeout),
            ("images", "image_lost", float(self.settings.image_timeout or 0.0)),
        ):
            if now - self.good_wall[key] > timeout:
                raise ServoTermination(
                    reason, f"no good message on {self.sv.channels[key]} for {now - self.good_wall[key]:.3f} s "
                    f"(timeout {timeout:g} s) at t = {self.rows.t[-1] if self.rows.t else 0.0:.3f} s",
                )  # fmt: skip
        return True

    def _converged(self) -> bool:
        """simulate's criterion on the last command: ||e|| <= convergence_ratio ||e(0)|| (e(0) the first non-zero)."""
        en = float(np.linalg.norm(self.rows.e[-1]))
        if self.e0 is None:
            self.e0 = en if en > 0 else None
            return False
        return en <= self.run.scenario.convergence_ratio * self.e0

    @property
    def duration(self) -> float:
        """Cell time (s, from the first frame) at which the run ends: --duration, else the scenario's."""
        return self.settings.duration if self.settings.duration is not None else self.run.scenario.duration

    def serve(self) -> tuple[str | None, str]:
        """Wait for the first messages, then answer every status until the end: (early end reason, message)."""
        try:
            self.sim.Initialize()
            have = {"status": False, "images": False}
            self.wait_first(have)
            while self.step(have):
                pass
            return None, ""
        except ServoTermination as exc:
            return exc.reason, exc.detail
        except KeyboardInterrupt:
            return "interrupted", "interrupted (Ctrl-C)"
        finally:
            self.end_holds()

    def end_holds(self) -> None:
        """Publish END_HOLDS holds at the status timeout's pace (a lost cell may come back and read one)."""
        if self.counts["statuses"] == 0:  # no measured position to hold
            if self.recorder is not None:
                self.recorder.close()
            return
        for i in range(END_HOLDS):
            try:
                self.publish(hold=True)
            except Exception:  # the hold is the measured position; never mask the run's end
                break
            if i + 1 < END_HOLDS:
                time.sleep(min(self.settings.status_timeout, 0.01))
        if self.recorder is not None:
            self.recorder.close()

    def result(self, reason: str | None, message: str, wall: float) -> SimulationResult:
        """The run as a SimulationResult (simulate's writers): rows per command, the verdict, the summary extras."""
        r, sv, sc = self.rows, self.sv, self.run.scenario
        arr = {k: np.array(getattr(r, k)) for k in ("t", "e", "v", "X_WC", "pixels", "q", "q_cmd", "image_utime")}
        k = len(sv.sensor.s_star)
        e = arr["e"].reshape(-1, k)
        reason, message = classify_outcome(reason, message, e, sc)
        surface = make_surface(sc.surface, sv.arm.X_WP)
        plane_W = np.concatenate([*map(np.atleast_1d, surface.plane(surface.pose(0.0)))])
        X_WC = arr["X_WC"].reshape(-1, 12)
        extra = {**final_pose_errors(X_WC, plane_W, sc.depth), **self.summary_extra()}
        res = SimulationResult(
            self.run.features, self.run.law, sc, "arm", arr["t"], e, arr["v"].reshape(-1, 6), X_WC,
            arr["pixels"].reshape(-1, len(sv.sensor.x_star_pixels)), reason, message, wall, sv.sensor.s_star, sv.sensor.x_star_pixels, extra,
            arr["q"].reshape(-1, 6), run=self.run,
        )  # fmt: skip
        res.extra["q_command_final"] = [float(v) for v in arr["q_cmd"][-1]] if len(arr["q_cmd"]) else None
        return res

    def summary_extra(self) -> dict:
        """summary.json figures of the LCM run: counts, refusals, the latency from frame arrival to command."""
        lat = np.array(self.rows.latency) * 1e3
        lat = lat[np.isfinite(lat)]
        s = self.settings
        return {
            "lcm_url": s.lcm_url,
            "channels": self.sv.channels,
            **self.counts,
            "refusals": sorted(self.refusals),
            "status_timeout_s": s.status_timeout,
            "image_timeout_s": s.image_timeout,
            "frame_to_first_command_ms_median": float(np.median(lat)) if lat.size else None,
            "frame_to_first_command_ms_max": float(lat.max()) if lat.size else None,
        }


class _Recorder:
    """Every message of the three channels into an LCM log file (lcm.EventLog), with its receive time (the
    servo's commands as it publishes them)."""

    def __init__(self, path: Path):
        import lcm as lcm_py

        self.log = lcm_py.EventLog(str(path), "w", overwrite=True)

    def write(self, channel: str, data: bytes) -> None:
        self.log.write_event(int(time.time() * 1e6), channel, data)

    def close(self) -> None:
        self.log.close()


def replay_log(run: RunConfig, log: Path, settings: ServoSettings) -> tuple[SimulationResult, np.ndarray]:
    """Feed the statuses and frames of a recorded run (``servo --record``) through the servo, as fast as it can.

    The log holds the messages as the live loop received them and each command as it was published: before each
    command, the live loop took the newest frame (if a new one) and the newest status. The replay hands the same
    messages to the same loop (memq://, no timeouts) and recomputes each command. Returns the run and, per
    recorded command, (utime, max |recomputed - recorded| over the joints, rad).
    """
    import lcm as lcm_py

    bus = DrakeLcm("memq://")
    loop = ServoLoop(run, dc.replace(settings, lcm_url="memq://", record=None), bus)
    ch, have = loop.sv.channels, {"status": False, "images": False}
    t_start = time.perf_counter()
    newest: dict[str, bytes | None] = {ch["status"]: None, ch["images"]: None}
    recomputed, recorded = [], []
    loop.sim.Initialize()
    for event in lcm_py.EventLog(str(log), "r"):
        if event.channel in newest:
            newest[event.channel] = event.data
            continue
        if event.channel != ch["command"]:
            continue
        msg = decode(lcmt_iiwa_command, event.data, ch["command"])
        recorded.append((msg.utime, np.array(msg.joint_position)))
        for name in (ch["images"], ch["status"]):  # the frame first, then the status, as the live loop
            if newest[name] is not None:
                bus.Publish(name, newest[name])
                bus.HandleSubscriptions(0)
                newest[name] = None
        if loop.status_in.count != loop.seen["status"]:
            loop.handle(not all(have.values()), have, 0.0)
        else:  # a command with no new status: one of the holds at the end of the run
            loop.publish(hold=True)
        recomputed.append(np.array(loop.sv.joint_command.GetOutputPort("q_command").Eval(loop._ctx["joint_command"])))
    if len(recorded) != len(recomputed):
        raise ConfigError(f"LOG: {len(recorded)} recorded commands, {len(recomputed)} recomputed")
    diffs = np.array([(u, float(np.max(np.abs(q - c)))) for (u, q), c in zip(recorded, recomputed)]).reshape(-1, 2)
    result = loop.result(None, "", time.perf_counter() - t_start)
    result.extra["max_command_difference_rad"] = float(diffs[:, 1].max()) if len(diffs) else None
    return result, diffs


def run_servo_lcm(run: RunConfig, settings: ServoSettings, lcm: DrakeLcm | None = None) -> SimulationResult:
    """One servo run over LCM (module docstring); the result carries the reason and the summary figures."""
    t_start = time.perf_counter()
    loop = ServoLoop(run, settings, lcm)
    reason, message = loop.serve()
    return loop.result(reason, message, time.perf_counter() - t_start)


def run_cell_lcm(run: RunConfig, lcm_url: str, *, suffix: str = "", duration: float = float("inf"),
                 compression: str = "none", realtime_rate: float = 1.0,
                 status_period: float = CELL_STATUS_PERIOD) -> tuple[str, float]:  # fmt: skip
    """Run the simulated cell in real time until ``duration`` (cell time) or Ctrl-C; (end reason, cell time)."""
    lcm = DrakeLcm(lcm_url)
    cell = BuildLcmCell(run, lcm, suffix=suffix, compression=compression, status_period=status_period)
    sim = Simulator(cell.diagram)
    ctx = sim.get_mutable_context()
    cell.joints.SetVectorState(cell.joints.GetMyMutableContextFromRoot(ctx), cell.q0)  # the status's q(0)
    sim.set_target_realtime_rate(realtime_rate)
    try:
        sim.Initialize()
        sim.AdvanceTo(duration)
    except ServoTermination as exc:
        print(f"ptp-drake cell: {exc.reason}: {exc.detail}", file=sys.stderr)
        return exc.reason, ctx.get_time()
    except KeyboardInterrupt:
        return "interrupted", ctx.get_time()
    return "time_limit", ctx.get_time()


__all__ = ["CHANNELS", "ServoLoop", "ServoSettings", "replay_log", "run_cell_lcm", "run_servo_lcm"]
