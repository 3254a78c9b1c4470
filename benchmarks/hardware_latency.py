"""Latency of ``ptp-drake servo``: from a frame's exposure utime to the first command computed from it.

A publisher thread plays a camera and an arm driver on udpm:// (127.0.0.1, ttl=0), stamping each message with the
wall clock (time.time(), as a driver would stamp its exposure): statuses at ``--status-rate`` Hz holding the arm at
q(0), and frames at the camera rate (25 Hz) rendered beforehand at the initial camera pose with the scenario's
noise (sensing/render.py FrameRenderer, formed like the rendered loop's whole frames). The servo (hardware/loop.py,
detection included) answers every status in this process. Printed: the latency from a frame's exposure to the
publication of the first command that uses it (median, 90th percentile, max; the goal is < 10 ms at 25 Hz), the
part of it spent before the frame reached the servo (LCM transport), how many frames were used, and the longest
time a frame waited before its first command (no frame may wait longer than one camera period).

    PYTHONPATH=. python benchmarks/hardware_latency.py [--duration 10] [--status-rate 200] [--compression none]
    PYTHONPATH=. python benchmarks/hardware_latency.py --quick   # 3 s
"""

from __future__ import annotations

import argparse
import os
import threading
import time

import numpy as np
from pydrake.lcm import DrakeLcm

from ptp_drake.arm.diagrams import arm_initial_configuration
from ptp_drake.arm.model import ArmModel
from ptp_drake.config import load_scenario
from ptp_drake.config.run import RunConfig
from ptp_drake.hardware.loop import ServoLoop, ServoSettings
from ptp_drake.hardware.messages import channel_names, image_message, status_message
from ptp_drake.poses import initial_camera_pose
from ptp_drake.sensing.render import FrameRenderer


def frames(run: RunConfig, n: int) -> list[np.ndarray]:
    """n formed frames at the initial camera pose (the panel frame plays the free camera's world)."""
    renderer = FrameRenderer(run.scenario)
    X_PC = initial_camera_pose(run.scenario)
    return [renderer.render(X_PC, t=k * run.scenario.period) for k in range(n)]


def play(url: str, q0: np.ndarray, images: list, period: float, status_rate: float, duration: float,
         compression: str, stop: threading.Event) -> None:  # fmt: skip
    """Publish statuses and frames stamped with the wall clock until ``duration`` or ``stop``."""
    lcm, ch = DrakeLcm(url), channel_names()
    encoded = [image_message(0, f, compression) for f in images]
    t0 = time.time()
    next_status, next_frame, k = t0, t0, 0
    while not stop.is_set() and time.time() - t0 < duration:
        now = time.time()
        if now >= next_frame:
            msg = encoded[k % len(encoded)]
            msg.header.utime = msg.images[0].header.utime = int(now * 1e6)
            lcm.Publish(ch["images"], msg.encode())
            next_frame += period
            k += 1
        if now >= next_status:
            lcm.Publish(ch["status"], status_message(int(now * 1e6), q0).encode())
            next_status += 1.0 / status_rate
        time.sleep(max(0.0, min(next_status, next_frame) - time.time()))


def latency_figures(loop: ServoLoop, period: float) -> dict:
    """Per frame used: exposure -> first command (ms), and its transport part; frames used."""
    r = loop.rows
    first = np.isfinite(np.array(r.latency))
    published = np.array(r.published)[first]
    exposure = np.array(r.image_utime).reshape(-1)[first] * 1e-6
    wait = np.array(r.latency)[first]
    total = (published - exposure) * 1e3
    return {
        "frames_published": loop.image_in.count,
        "frames_used": int(first.sum()),
        "latency_ms": total,
        "transport_ms": total - wait * 1e3,
        "longest_wait_ms": float(wait.max() * 1e3) if wait.size else float("nan"),
        "period_ms": period * 1e3,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--status-rate", type=float, default=200.0)
    ap.add_argument("--compression", default="none", choices=["none", "zlib", "png", "jpeg"])
    ap.add_argument("--scenario", default="misaligned-in-image")
    ap.add_argument("--port", type=int, default=7800 + os.getpid() % 100)
    ap.add_argument("--quick", action="store_true", help="3 s")
    args = ap.parse_args()
    duration = 3.0 if args.quick else args.duration
    run = RunConfig(scenario=load_scenario(args.scenario), plant="arm", sensing="rendered").validate()
    url = f"udpm://239.255.76.67:{args.port}?ttl=0&recv_buf_size=4194304"
    q0 = arm_initial_configuration(ArmModel(run.arm), run.scenario)
    images = frames(run, 3 if args.quick else 8)
    settings = ServoSettings(url, status_timeout=1.0, image_timeout=1.0, wait=10.0, duration=duration - 0.5)
    loop = ServoLoop(run, settings)
    stop = threading.Event()
    player = threading.Thread(
        target=play, args=(url, q0, images, run.scenario.period, args.status_rate, duration, args.compression, stop)
    )
    load = os.getloadavg()[0]
    player.start()
    t_cpu = time.process_time()
    reason, message = loop.serve()
    stop.set()
    player.join()
    cpu = time.process_time() - t_cpu
    f = latency_figures(loop, run.scenario.period)
    lat, tr = f["latency_ms"], f["transport_ms"]
    print(f"servo {run.scenario.name}, {args.compression} frames, statuses at {args.status_rate:g} Hz, "
          f"{duration:g} s, load {load:.1f}: ended {reason or 'at its duration'} {message}")  # fmt: skip
    answered = loop.counts["statuses"]
    print(
        f"statuses answered {answered} ({answered / (duration - 0.5):.1f} commands/s of {args.status_rate:g} "
        f"statuses/s), frames used {f['frames_used']} of {f['frames_published']}"
    )
    if lat.size:
        print(
            f"exposure -> first command: median {np.median(lat):.2f} ms, 90th percentile {np.percentile(lat, 90):.2f} "
            f"ms, max {lat.max():.2f} ms (goal < 10 ms); of which transport median {np.median(tr):.2f} ms"
        )
        print(f"longest wait of a frame for its first command {f['longest_wait_ms']:.2f} ms "
              f"(one period = {f['period_ms']:g} ms, {f['longest_wait_ms'] / f['period_ms']:.2f}x); "
              f"CPU of this process {cpu / duration * 100:.0f} % of one core, {cpu / max(f['frames_used'], 1) * 1e3:.1f} "
              "ms per frame used")  # fmt: skip


if __name__ == "__main__":
    main()
