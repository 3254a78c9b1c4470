"""Speed of the rendered sensing: ms per stage and the rendered loop against real time.

Stages, per frame, over ``--frames`` random camera poses of the ``ideal`` scene (sensing/accuracy.py
sample_pose): render (RgbdSensor colour image, RenderEngineVtk), formation (blur, noise, 8 bits),
detection (channel, top-hat threshold, connected components, centroids) and identification (epipolar
segments). Then a ``--duration`` s rendered run (corrected, constant, 40 ms) and its real-time factor,
and the accuracy sweep figures (RMS, max, identification) over 50 poses of each kind.

    PYTHONPATH=. python benchmarks/bench_sensing.py [--frames 100] [--duration 10] [--no-sweep]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ptp_drake.config import load_scenario
from ptp_drake.sensing.accuracy import KINDS, accuracy_sweep, sample_pose
from ptp_drake.sensing.detect import DetectorParams, detect_blobs, to_channel
from ptp_drake.sensing.identify import EpipolarModel, identify
from ptp_drake.sensing.render import FrameRenderer
from ptp_drake.simulate import simulate


def stage_times(n: int) -> dict:
    """Median and 90th-percentile ms of each stage over n frames."""
    sc = load_scenario("ideal")
    renderer = FrameRenderer(sc)
    model = EpipolarModel.from_scenario(sc)
    params = DetectorParams.from_sensing(sc.sensing)
    rng = np.random.default_rng(0)
    cam, form = renderer.camera, renderer.formation
    stages = ("render", "formation", "detection", "identification")
    wall = {k: [] for k in stages}
    cpu = {k: [] for k in stages}
    renderer.render(sample_pose(sc, rng))  # warm-up (VTK pipeline, textures)
    clocks = (time.perf_counter, time.process_time)
    for k in range(n):
        renderer.set_pose(sample_pose(sc, rng), 0.04 * (k + 1))
        t = [[c() for c in clocks]]
        cam.color_image_output_port().Eval(cam.GetMyContextFromRoot(renderer.context))
        t.append([c() for c in clocks])
        img = form.GetOutputPort("image").Eval(form.GetMyContextFromRoot(renderer.context)).data[:, :, 0]
        t.append([c() for c in clocks])
        blobs = detect_blobs(to_channel(img, sc.sensing.channel), params)
        t.append([c() for c in clocks])
        identify(blobs.centroids, model, sc.sensing.epipolar_tolerance_px)
        t.append([c() for c in clocks])
        for i, key in enumerate(stages):
            wall[key].append(1e3 * (t[i + 1][0] - t[i][0]))
            cpu[key].append(1e3 * (t[i + 1][1] - t[i][1]))
    return {k: (float(np.median(wall[k])), float(np.percentile(wall[k], 90)), float(np.median(cpu[k]))) for k in stages}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--no-sweep", action="store_true", help="skip the accuracy sweeps")
    args = ap.parse_args()
    st = stage_times(args.frames)
    total = sum(v[0] for v in st.values())
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print(f"per frame over {args.frames} poses, ms: wall median / wall 90th percentile / CPU median (this process)")
    for k, (med, p90, c) in st.items():
        print(f"  {k:15s} {med:7.2f} / {p90:7.2f} / {c:7.2f}")
    cpu_total = sum(v[2] for v in st.values())
    print(f"  {'total':15s} {total:7.2f} wall, {cpu_total:.2f} CPU (the control period is 40 ms)")
    print(
        f"  detector (detection + identification) {st['detection'][0] + st['identification'][0]:.2f} ms wall, "
        f"{st['detection'][2] + st['identification'][2]:.2f} ms CPU per frame"
    )
    sc = load_scenario("ideal")
    sc.duration = args.duration
    t0, c0 = time.perf_counter(), time.process_time()
    r = simulate(sc, "corrected", "constant", sensing="rendered")
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(
        f"rendered loop, corrected/constant/ideal, {args.duration:g} s at 40 ms: wall {wall:.2f} s, CPU {cpu:.2f} s "
        f"(building included) = {r.sim_time_s / wall:.2f}x real time (wall), {r.sim_time_s / cpu:.2f}x (CPU); "
        f"{r.reason}, lost frames {r.extra['lost_frames']}"
    )
    if not args.no_sweep:
        for kind in KINDS:
            s = accuracy_sweep(load_scenario("ideal"), 50, kind, seed=1).stats()
            print(
                f"accuracy sweep, 50 poses, {kind:10s}: RMS {s['rms_px']:.3f} px, max {s['max_px']:.3f} px, "
                f"identification correct {100 * s['identification_correct']:.0f} %, swapped {s['swapped']}, "
                f"frames with a rejected blob {s['rejected_frames']}"
            )


if __name__ == "__main__":
    main()
