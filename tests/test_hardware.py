"""The LCM hardware interface (hardware/, ptp-drake servo and cell, docs/hardware.md).

Messages: encoded by the project and decoded back, against frames and conversions made here with numpy and
OpenCV; refusals of messages built here field by field. The safe command against its closed form and bounds.
Then the servo as a separate process against messages this test publishes itself with DrakeLcm (a status with 7
joints, frames that stop), and against the simulated cell in a second process (killed mid-run; a whole run that
converges where the in-process ``simulate --plant arm --sensing rendered`` of the same scenario goes).
"""

from __future__ import annotations

import dataclasses as dc
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from drake import lcmt_iiwa_command, lcmt_image, lcmt_image_array
from pydrake.common.yaml import yaml_dump_typed
from pydrake.lcm import DrakeLcm

from ptp_drake.arm.diagrams import arm_initial_configuration
from ptp_drake.arm.model import ArmModel
from ptp_drake.config import load_scenario
from ptp_drake.config.run import RunConfig
from ptp_drake.hardware.messages import (
    MessageError,
    channel_names,
    decode,
    image_frame,
    image_message,
    status_message,
    status_positions,
)
from ptp_drake.hardware.systems import JointCommand, safe_command
from ptp_drake.poses import initial_camera_pose

ROOT = Path(__file__).resolve().parents[1]
W, H = 782, 582
_PORTS = iter(range(7600 + 16 * (os.getpid() % 40), 7616 + 16 * (os.getpid() % 40)))


def url() -> str:
    """A udpm URL on a port of this test process alone (loopback, ttl 0)."""
    return f"udpm://239.255.76.67:{next(_PORTS)}?ttl=0&recv_buf_size=4194304"


def _frame(seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, (H, W), dtype=np.uint8)


# --- messages ---


@pytest.mark.parametrize("compression", ["none", "zlib", "png"])
def test_grey_frames_come_back_exactly(compression):
    frame = _frame(1)
    arr = decode(lcmt_image_array, image_message(123, frame, compression).encode(), "IMAGES")
    assert arr.images[0].header.utime == 123
    np.testing.assert_array_equal(image_frame(arr, W, H), frame)


def test_rgb_frame_is_converted_as_opencv_does_and_jpeg_stays_close():
    rgb = np.random.default_rng(2).integers(0, 256, (H, W, 3), dtype=np.uint8)
    got = image_frame(decode(lcmt_image_array, image_message(0, rgb).encode(), "IMAGES"), W, H)
    np.testing.assert_array_equal(got, cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    smooth = cv2.GaussianBlur(_frame(3), (0, 0), 4.0)  # JPEG is lossy: its error on a smooth frame, not on noise
    jpeg = image_frame(decode(lcmt_image_array, image_message(0, smooth, "jpeg", 95).encode(), "IMAGES"), W, H)
    assert cv2.PSNR(jpeg, smooth) > 40.0


def test_malformed_messages_are_refused_with_one_line():
    status7 = status_message(5, np.zeros(7))
    with pytest.raises(MessageError, match=r"^PTP_ARM_STATUS: num_joints = 7, expected 6 .*refused$"):
        status_positions(status7, 6)
    small = image_message(0, np.zeros((480, 640), np.uint8))
    with pytest.raises(MessageError, match=r"image of 640x480 px, expected 782x582"):
        image_frame(small, W, H)
    wrong = image_message(0, _frame())
    wrong.images[0].channel_type = lcmt_image.CHANNEL_TYPE_FLOAT32
    with pytest.raises(MessageError, match=r"expected PIXEL_FORMAT_GRAY or PIXEL_FORMAT_RGB with CHANNEL_TYPE_UINT8"):
        image_frame(wrong, W, H)
    truncated = image_message(0, _frame())
    truncated.images[0].data = truncated.images[0].data[:1000]
    with pytest.raises(MessageError, match=r"image data do not decode"):
        image_frame(truncated, W, H)
    with pytest.raises(MessageError, match=r"^PTP_CAMERA_IMAGES: not an lcmt_image_array"):
        decode(lcmt_image_array, status7.encode(), "PTP_CAMERA_IMAGES")


# --- the safe command ---


def test_safe_command_is_the_integrated_step_unless_a_bound_applies():
    rng = np.random.default_rng(4)
    arm = ArmModel()
    dt = 0.005
    for _ in range(200):
        q_meas = rng.uniform(arm.q_lower, arm.q_upper)
        q_prev = q_meas + rng.normal(0.0, 0.01, 6)
        qdot = rng.normal(0.0, 2.0, 6)
        cmd = safe_command(q_prev, q_meas, qdot, dt, arm.q_lower, arm.q_upper, arm.v_max)
        assert np.all(np.abs(cmd - q_meas) <= arm.v_max * dt + 1e-15)  # never a jump
        free = np.clip(q_prev + qdot * dt, arm.q_lower, arm.q_upper)
        inside = np.abs(free - q_meas) <= arm.v_max * dt
        np.testing.assert_array_equal(cmd[inside], free[inside])
        assert np.all((cmd >= arm.q_lower - 1e-15) | ~inside) and np.all((cmd <= arm.q_upper + 1e-15) | ~inside)


def test_joint_command_holds_the_measured_position_when_a_spot_is_lost_or_asked():
    arm = ArmModel()
    jc = JointCommand(arm.q_lower, arm.q_upper, arm.v_max, 0.005)
    ctx = jc.CreateDefaultContext()
    q, qdot = np.array(arm.config.q_nominal), np.full(6, 0.1)
    for name, v in (("q", q), ("qdot", qdot), ("valid", np.ones(4)), ("hold", [0.0])):
        jc.GetInputPort(name).FixValue(ctx, v)

    def answer(utime):
        jc.GetInputPort("utime").FixValue(ctx, [utime])
        jc.ExecuteForcedEvents(ctx)
        msg = jc.GetOutputPort("command").Eval(ctx)
        return msg.utime, np.array(msg.joint_position)

    assert answer(1_000_000)[1].tolist() == q.tolist()  # the first status: nothing to integrate from
    utime, cmd = answer(1_005_000)
    assert utime == 1_005_000 and np.allclose(cmd, q + 0.005 * qdot, rtol=0, atol=1e-15)
    jc.GetInputPort("valid").FixValue(ctx, [1.0, 0.0, 1.0, 1.0])
    assert answer(1_010_000)[1].tolist() == q.tolist()
    jc.GetInputPort("valid").FixValue(ctx, np.ones(4))
    jc.GetInputPort("hold").FixValue(ctx, [1.0])
    assert answer(1_015_000)[1].tolist() == q.tolist()


# --- the servo process against messages published here ---


def _servo(lcm_url: str, out: Path, *extra: str, scenario: str = "misaligned-in-image", features: str = "corrected"):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "ptp_drake.cli", "servo", "--lcm-url", lcm_url, "--scenario", scenario,
           "--features", features, "--law", "constant", "--no-plots", "--wait", "120", "--out", str(out), *extra]  # fmt: skip
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class FakeCell:
    """Statuses (q0, 100 Hz) and frames (rendered at the initial pose, 25 Hz) published from a thread with
    DrakeLcm; ``seven_joints``/``frames_on`` switch what it sends; the commands it receives with their arrival."""

    def __init__(self, lcm_url: str, scenario: str = "misaligned-in-image"):
        from ptp_drake.sensing.render import FrameRenderer

        self.run = RunConfig(scenario=load_scenario(scenario), plant="arm", sensing="rendered")
        self.q0 = arm_initial_configuration(ArmModel(), self.run.scenario)
        self.frame = FrameRenderer(self.run.scenario).render(initial_camera_pose(self.run.scenario))
        self.url, self.ch = lcm_url, channel_names()
        self.seven_joints, self.frames_on, self.stop = False, True, threading.Event()
        self.commands: list = []  # (arrival, utime, q)
        self.last_good = {"status": 0.0, "frame": 0.0}
        self.thread = threading.Thread(target=self._play, daemon=True)
        self.thread.start()

    def _play(self):
        lcm = DrakeLcm(self.url)
        lcm.Subscribe(self.ch["command"], lambda d: self.commands.append(
            (time.monotonic(), lcmt_iiwa_command.decode(d).utime, np.array(lcmt_iiwa_command.decode(d).joint_position))
        ))  # fmt: skip
        k = 0
        while not self.stop.is_set():
            utime = int(k * 10_000)
            if k % 4 == 0 and self.frames_on:
                lcm.Publish(self.ch["images"], image_message(utime, self.frame).encode())
                self.last_good["frame"] = time.monotonic()
            q = np.append(self.q0, 0.0) if self.seven_joints else self.q0
            lcm.Publish(self.ch["status"], status_message(utime, q).encode())
            if not self.seven_joints:
                self.last_good["status"] = time.monotonic()
            lcm.HandleSubscriptions(10)
            k += 1

    def wait_commands(self, n: int, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while len(self.commands) < n:
            assert time.monotonic() < deadline, "the servo answered no statuses"
            time.sleep(0.05)


def _finish(proc: subprocess.Popen, cell: FakeCell, out: Path) -> tuple[int, str, dict]:
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        cell.stop.set()
        cell.thread.join()
    assert (out / "summary.json").is_file(), err
    return proc.returncode, err, json.loads((out / "summary.json").read_text())


def _moving(cell: FakeCell) -> bool:
    return any(not np.array_equal(q, cell.q0) for _, _, q in cell.commands)


def test_servo_refuses_a_status_with_seven_joints_and_holds(tmp_path):
    cell = FakeCell(url())
    proc = _servo(cell.url, tmp_path, "--status-timeout", "0.3", "--image-timeout", "1")
    cell.wait_commands(30)
    assert _moving(cell)  # the servo moves before: the holds below are not its ordinary commands
    n = len(cell.commands)
    cell.seven_joints = True
    rc, err, summary = _finish(proc, cell, tmp_path)
    assert rc == 1 and summary["reason"] == "status_lost", err
    line = [x for x in err.splitlines() if "num_joints = 7" in x]
    assert line == [
        "ptp-drake servo: PTP_ARM_STATUS: num_joints = 7, expected 6 (the joints of the arm model, in its order); "
        "message refused; holding the last measured position"
    ]
    assert "Traceback" not in err and summary["refused_statuses"] > 0
    held = [np.array_equal(q, cell.q0) for _, _, q in cell.commands[n:]]  # answers in flight may come first
    assert True in held and all(held[held.index(True) :])  # from the first hold on, every answer is the hold


def test_ctrl_c_publishes_a_hold_then_exits_130(tmp_path):
    cell = FakeCell(url())
    proc = _servo(cell.url, tmp_path, "--status-timeout", "1", "--image-timeout", "1")
    cell.wait_commands(30)
    assert _moving(cell)
    proc.send_signal(signal.SIGINT)
    sent = time.monotonic()
    rc, err, summary = _finish(proc, cell, tmp_path)
    assert rc == 130 and summary["reason"] == "interrupted" and "a hold was published" in err, err
    held = [np.array_equal(q, cell.q0) for t, _, q in cell.commands if t > sent]
    assert held and held[-1]  # the last command is the hold (the arm is never left moving)


def test_servo_ends_with_image_lost_when_the_frames_stop(tmp_path):
    cell = FakeCell(url())
    timeout = 0.5
    log = tmp_path / "run.lcmlog"
    proc = _servo(cell.url, tmp_path / "out", "--status-timeout", "1", "--image-timeout", str(timeout), "--record",
                  str(log))  # fmt: skip
    cell.wait_commands(30)
    cell.frames_on = False
    stopped = cell.last_good["frame"]
    rc, err, summary = _finish(proc, cell, tmp_path / "out")
    assert rc == 1 and summary["reason"] == "image_lost", err
    holds = [t for t, _, q in cell.commands if t > stopped and np.array_equal(q, cell.q0)]
    assert holds, "no hold after the frames stopped"
    assert timeout <= holds[0] - stopped <= timeout + 0.2
    import lcm

    events = [(event.channel, event.data) for event in lcm.EventLog(str(log), "r")]
    ch = channel_names()
    logged = [lcmt_iiwa_command.decode(d) for c, d in events if c == ch["command"]]
    logged_iter = iter((m.utime, tuple(m.joint_position)) for m in logged)
    # every command the bus carried to the cell is in the log, in the same order
    assert all(any(x == (u, tuple(q)) for x in logged_iter) for _, u, q in cell.commands)
    n_status, n_frames = (sum(c == name for c, _ in events) for name in (ch["status"], ch["images"]))
    assert n_status >= summary["statuses"] and n_frames >= summary["frames"], (n_status, n_frames, summary)

    # The replay recomputes every recorded command from the recorded statuses and frames.
    from ptp_drake.cli.main import main

    rc = main(["replay", str(log), "--scenario", "misaligned-in-image", "--features", "corrected", "--law", "constant",
               "--no-plots", "--out", str(tmp_path / "replay")])  # fmt: skip
    assert rc == 0
    diffs = np.genfromtxt(tmp_path / "replay" / "commands.csv", delimiter=",", names=True)
    assert len(diffs) == len(logged) and np.all(diffs["max_abs_difference_rad"] <= 1e-9)
    assert np.ptp([m.joint_position[0] for m in logged]) > 1e-6  # the commands moved: the comparison is not trivial


def test_servo_of_a_three_laser_layout_answers_holds_and_replays(tmp_path):
    """A 3-laser ring on the misaligned-in-image mount: the servo answers with moving commands from 3 spots, holds
    when the frames stop, and the replay recomputes every recorded command (a second route)."""
    from ptp_drake.cli.main import main
    from ptp_drake.config import ring_layout

    sc = dc.replace(load_scenario("misaligned-in-image"), name="three")
    sc.cross = dc.replace(sc.cross, layout=ring_layout(3, 0.12))
    path = tmp_path / "three.yaml"
    path.write_text(yaml_dump_typed(sc))
    cell = FakeCell(url(), str(path))
    log = tmp_path / "run.lcmlog"
    proc = _servo(cell.url, tmp_path / "out", "--status-timeout", "1", "--image-timeout", "0.5", "--record", str(log),
                  scenario=str(path), features="points")  # fmt: skip
    cell.wait_commands(30)
    cell.frames_on = False
    rc, err, summary = _finish(proc, cell, tmp_path / "out")
    assert rc == 1 and summary["reason"] == "image_lost", err
    assert _moving(cell), "the 3-laser servo never moved the arm"
    rc = main(["replay", str(log), "--scenario", str(path), "--features", "points", "--law", "constant",
               "--no-plots", "--out", str(tmp_path / "replay")])  # fmt: skip
    assert rc == 0
    diffs = np.genfromtxt(tmp_path / "replay" / "commands.csv", delimiter=",", names=True)
    assert len(diffs) > 30 and np.all(diffs["max_abs_difference_rad"] <= 1e-9)


# --- two processes: the cell and the servo ---


def _cell(lcm_url: str, scenario: str, *extra: str) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "ptp_drake.cli", "cell", "--lcm-url", lcm_url, "--scenario", scenario, *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


class Listener:
    """Statuses and commands seen on the bus (arrival, utime, q), from a thread."""

    def __init__(self, lcm_url: str):
        from drake import lcmt_iiwa_status

        self.status: list = []
        self.commands: list = []
        self.stop = threading.Event()
        ch = channel_names()

        def loop():
            lcm = DrakeLcm(lcm_url)
            lcm.Subscribe(ch["status"], lambda d: self.status.append(
                (time.monotonic(), np.array(lcmt_iiwa_status.decode(d).joint_position_measured))))  # fmt: skip
            lcm.Subscribe(ch["command"], lambda d: self.commands.append(
                (time.monotonic(), np.array(lcmt_iiwa_command.decode(d).joint_position))))  # fmt: skip
            while not self.stop.is_set():
                lcm.HandleSubscriptions(10)

        self.thread = threading.Thread(target=loop, daemon=True)
        self.thread.start()


@pytest.mark.slow
def test_killing_the_cell_ends_the_servo_with_status_lost_and_a_hold(tmp_path):
    lcm_url, timeout = url(), 1.0  # 1 s: a loaded machine's cell stalls for a render, longer than 50 ms
    bus = Listener(lcm_url)
    cell = _cell(lcm_url, "misaligned-in-image", "--realtime-rate", "0.5")
    servo = _servo(lcm_url, tmp_path, "--status-timeout", str(timeout), "--image-timeout", "3")
    try:
        deadline = time.monotonic() + 120
        while len(bus.commands) < 20:
            assert time.monotonic() < deadline and servo.poll() is None, "the servo answered no statuses"
            time.sleep(0.05)
        cell.send_signal(signal.SIGKILL)
        cell.wait()
        _, err = servo.communicate(timeout=60)
    finally:
        bus.stop.set()
        for p in (cell, servo):
            if p.poll() is None:
                p.kill()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert servo.returncode == 1 and summary["reason"] == "status_lost", err
    t_last = bus.status[-1][0]
    q_hold = bus.commands[-1][1]  # the servo's last words
    assert any(np.array_equal(q_hold, q) for _, q in bus.status[-50:])  # a measured position: the hold
    holds = [t for t, q in bus.commands if t > t_last and np.array_equal(q, q_hold)]
    assert timeout <= holds[0] - t_last <= timeout + 0.2  # (the answers to the last statuses may come before)


@pytest.mark.slow
def test_cell_and_servo_converge_where_simulate_goes(tmp_path):
    """The two processes over udpm:// end where the in-process rendered arm run is at the same ||e||."""
    from pydrake.math import RotationMatrix

    from ptp_drake.simulate import simulate
    from ptp_drake.systems import vector_to_pose

    sc = dc.replace(load_scenario("misaligned-in-image"), name="fast", gain=0.3, convergence_ratio=0.05)
    (tmp_path / "fast.yaml").write_text(yaml_dump_typed(sc))
    lcm_url = url()
    cell = _cell(lcm_url, str(tmp_path / "fast.yaml"), "--realtime-rate", "0.1")
    servo = _servo(lcm_url, tmp_path / "out", "--scenario", str(tmp_path / "fast.yaml"), "--status-timeout", "3",
                   "--image-timeout", "5")  # fmt: skip
    try:
        _, err = servo.communicate(timeout=900)
    finally:
        cell.kill()
        cell.wait()
    assert servo.returncode == 0, err
    traj = np.genfromtxt(tmp_path / "out" / "trajectory.csv", delimiter=",", names=True)
    e_end = np.linalg.norm([traj[f"e{i}"][-1] for i in (1, 2, 3)])
    X = ArmModel().X_WC([traj[f"q{j}"][-1] for j in range(1, 7)])
    res = simulate(RunConfig(scenario=sc, plant="arm", sensing="rendered"))
    n = np.linalg.norm(res.e, axis=1)
    i = int(np.argmax((n <= e_end) & (n > 0)))
    a = (n[i - 1] - e_end) / (n[i - 1] - n[i])  # the simulated pose at the servo's final ||e||, between 2 samples
    (R0, p0), (R1, p1) = vector_to_pose(res.X_WC[i - 1]), vector_to_pose(res.X_WC[i])
    p = (1 - a) * p0 + a * p1
    assert np.linalg.norm(p - X.translation()) < 1e-3
    quat = RotationMatrix(R0).ToQuaternion().slerp(a, RotationMatrix(R1).ToQuaternion())
    R_err = RotationMatrix(quat).inverse() @ X.rotation()
    assert np.degrees(R_err.ToAngleAxis().angle()) < 0.1


def test_a_users_robot_description_is_part_of_the_run(tmp_path):
    """The same arm under other names (joints, base and camera frames) gives the same camera poses and limits."""
    from ptp_drake.config import ArmConfig

    text = (ROOT / "models" / "ptp_arm.urdf").read_text()
    for old, new in (("camera_link", "my_camera"), ("base_link", "my_base"), ("_joint", "_axis")):
        text = text.replace(old, new)
    (tmp_path / "my_arm.urdf").write_text(text)
    mine = ArmModel(ArmConfig(urdf=str(tmp_path / "my_arm.urdf"), base_frame="my_base", camera_frame="my_camera"))
    ours = ArmModel()
    assert mine.joint_names == [n.replace("_joint", "_axis") for n in ours.joint_names]
    q = np.array(ours.config.q_nominal) + 0.1
    assert mine.X_WC(q).IsExactlyEqualTo(ours.X_WC(q))
    np.testing.assert_array_equal(mine.v_max, ours.v_max)
    with pytest.raises(Exception, match=r"arm.urdf: .*6 joints and a frame 'flange'"):
        ArmModel(ArmConfig(urdf=str(tmp_path / "my_arm.urdf"), base_frame="my_base", camera_frame="flange"))


def test_camera_bridge_publishes_every_frame_of_a_video_in_order_at_the_rate(tmp_path):
    video = tmp_path / "spots.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (W, H))
    levels = [20 + 10 * k for k in range(12)]  # each frame a uniform grey level: its index survives MJPG
    for level in levels:
        writer.write(np.full((H, W, 3), level, np.uint8))
    writer.release()
    lcm_url, rate, got = url(), 20.0, []
    bus = DrakeLcm(lcm_url)
    bus.Subscribe("PTP_CAMERA_IMAGES", lambda d: got.append(decode(lcmt_image_array, d, "PTP_CAMERA_IMAGES")))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-m", "ptp_drake.cli", "camera", "--source", str(video), "--lcm-url",
                             lcm_url, "--rate", str(rate)], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    while proc.poll() is None or bus.HandleSubscriptions(50) > 0:
        bus.HandleSubscriptions(10)
    assert proc.returncode == 0, proc.stderr.read()
    expected = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in _read_all(video)]  # OpenCV's reading of the file
    frames = [image_frame(arr, W, H) for arr in got]  # the servo's decoding of each message
    assert len(frames) == len(expected) == len(levels)
    for f, e, level in zip(frames, expected, levels):
        np.testing.assert_array_equal(f, e)
        assert abs(float(np.median(f)) - level) <= 2  # in order
    dt = np.diff([arr.images[0].header.utime * 1e-6 for arr in got])
    assert abs(np.median(dt) - 1 / rate) < 0.2 / rate


def _read_all(path: Path) -> list:
    cap, out = cv2.VideoCapture(str(path)), []
    while True:
        ok, frame = cap.read()
        if not ok:
            return out
        out.append(frame)


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
def test_the_cell_executes_a_position_command(mode):
    """A command published here moves the cell's arm there: at the next status (kinematic), or tracked by the
    1 ms plant's inverse dynamics to 1e-3 of the step within 0.3 s (dynamic)."""
    from pydrake.systems.analysis import Simulator

    from ptp_drake.hardware.diagrams import BuildLcmCell
    from ptp_drake.hardware.messages import command_message

    lcm_url = url()
    run = RunConfig(scenario=load_scenario("misaligned-in-image"), plant="arm", sensing="rendered", arm_mode=mode)
    cell = BuildLcmCell(run.validate(), DrakeLcm(lcm_url))
    sim = Simulator(cell.diagram)
    ctx = sim.get_mutable_context()
    cell.joints.SetVectorState(cell.joints.GetMyMutableContextFromRoot(ctx), cell.q0)
    sim.Initialize()
    sim.AdvanceTo(0.01)
    target = cell.q0 + np.array([0.01, -0.01, 0.01, 0.0, 0.01, -0.01])
    DrakeLcm(lcm_url).Publish(channel_names()["command"], command_message(0, target).encode())
    time.sleep(0.2)  # the datagram reaches the cell's socket; its LcmInterfaceSystem takes it at the next step
    sim.AdvanceTo(0.3)
    q = cell.joints.get_output_port().Eval(cell.joints.GetMyContextFromRoot(ctx))
    if mode == "kinematic":
        np.testing.assert_array_equal(q, target)
    else:
        # PD at 40 rad/s, critically damped, 0.29 s after the step: e^-11.6 (1 + 11.6) = 1.2e-4 of it left for a
        # perfect plant model; the one-period spike of the commanded rate adds a few times that
        assert np.max(np.abs(q - target)) < 1e-3 * 0.01


@pytest.mark.parametrize(
    "args, message",
    [
        (["servo", "--lcm-url", "http://x", "--out", "o"], "--lcm-url: expected udpm://GROUP:PORT?ttl=N or memq://"),
        (["servo", "--lcm-url", "memq://", "--status-timeout", "0", "--out", "o"], "--status-timeout: must be in (0"),
        (["cell", "--lcm-url", "memq://", "--status-period", "0.05"], "--status-period: must be in [0.002, 0.01] s"),
        (["replay", "missing.lcmlog", "--out", "o"], "LOG: missing.lcmlog does not exist"),
        (["camera", "--source", "missing.avi", "--lcm-url", "memq://"], "--source: missing.avi is neither"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch, args, message):
    from ptp_drake.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "o").exists()  # no work, no output
