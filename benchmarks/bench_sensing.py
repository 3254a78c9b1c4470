"""Speed of the rendered sensing: ms per stage and the rendered loop's real-time factor beside the analytic loop's.

Stages, per frame, over ``--frames`` random camera poses of the ``ideal`` scene (sensing/accuracy.py
sample_pose), for both look regions (sensing.look_region): render (``full``: the RgbdSensor's whole colour
image; ``epipolar``: the windows around the epipolar segments, look.WindowedCamera; RenderEngineVtk both),
formation (blur, noise, 8 bits), detection (channel, top-hat threshold, connected components, centroids)
and identification (epipolar segments). Then runs of ``--duration`` s (ideal, corrected, constant, 40 ms,
free camera) with the rendered sensing (both look regions) and with the analytic one, in this process: the
real-time factor in wall time of the whole ``simulate`` call (building included) and the marginal one
((D - d) / (wall(D) - wall(d)) against a d = D / 10 run), the minimum and maximum over ``--repeat`` runs,
with the CPU time of this process beside them (llvmpipe's threads included: the machine may be shared).
Last, the accuracy sweep figures (RMS, max, identification) over 50 poses of each kind, whole frames and
windowed ones.

    PYTHONPATH=. python benchmarks/bench_sensing.py [--frames 100] [--duration 30] [--repeat 3] [--no-sweep]
    PYTHONPATH=. python benchmarks/bench_sensing.py --quick   # 5 frames, 2 s, one run, no sweep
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
from ptp_drake.sensing.look import look_windows
from ptp_drake.sensing.render import FrameRenderer
from ptp_drake.simulate import simulate

STAGES = ("render", "formation", "detection", "identification")
LOOKS = ("full", "epipolar")


def stage_times(n: int) -> dict:
    """{look: {stage: (wall median, wall 90th percentile, CPU median) ms}} over the same n frames."""
    sc = load_scenario("ideal")
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    renderer = FrameRenderer(sc, look=look)
    params = DetectorParams.from_sensing(sc.sensing)
    mask = look.mask()
    chains = {
        "full": (renderer.camera.color_image_output_port(), renderer.formation, None),
        "epipolar": (renderer.look_camera.GetOutputPort("windows"), renderer.look_formation, mask),
    }
    rng = np.random.default_rng(0)
    wall = {k: {s: [] for s in STAGES} for k in LOOKS}
    cpu = {k: {s: [] for s in STAGES} for k in LOOKS}
    renderer.render(sample_pose(sc, rng))  # warm-up (VTK pipeline, textures)
    renderer.render(sample_pose(sc, rng), windowed=True)
    clocks = (time.perf_counter, time.process_time)
    for k in range(n):
        renderer.set_pose(sample_pose(sc, rng), 0.04 * (k + 1))
        for name, (port, form, m) in chains.items():
            t = [[c() for c in clocks]]
            port.Eval(port.get_system().GetMyContextFromRoot(renderer.context))
            t.append([c() for c in clocks])
            img = form.GetOutputPort("image").Eval(form.GetMyContextFromRoot(renderer.context)).data[:, :, 0]
            t.append([c() for c in clocks])
            blobs = detect_blobs(to_channel(img, sc.sensing.channel), params, m)
            t.append([c() for c in clocks])
            identify(blobs.centroids, model, sc.sensing.epipolar_tolerance_px)
            t.append([c() for c in clocks])
            for i, key in enumerate(STAGES):
                wall[name][key].append(1e3 * (t[i + 1][0] - t[i][0]))
                cpu[name][key].append(1e3 * (t[i + 1][1] - t[i][1]))
    return {
        name: {
            s: (
                float(np.median(wall[name][s])),
                float(np.percentile(wall[name][s], 90)),
                float(np.median(cpu[name][s])),
            )
            for s in STAGES
        }
        for name in LOOKS
    }


def _timed_run(duration: float, sensing: str, look: str) -> tuple[float, float, object]:
    sc = load_scenario("ideal")
    sc.duration = duration
    sc.sensing.look_region = look
    t0, c0 = time.perf_counter(), time.process_time()
    r = simulate(sc, "corrected", "constant", sensing=sensing)
    return time.perf_counter() - t0, time.process_time() - c0, r


def loop_rates(duration: float, repeat: int) -> dict:
    """{label: {"whole": [(wall, cpu) real-time factors], "marginal": [...], "result": last result}}."""
    short = duration / 10.0
    runs = {"rendered, epipolar": ("rendered", "epipolar"), "rendered, full": ("rendered", "full"),
            "analytic": ("analytic", "epipolar")}  # fmt: skip
    out: dict = {k: {"whole": [], "marginal": []} for k in runs}
    for _ in range(repeat):
        for label, (sensing, look) in runs.items():
            w_s, c_s, r_s = _timed_run(short, sensing, look)
            w, c, r = _timed_run(duration, sensing, look)
            sim, more = r.sim_time_s, r.sim_time_s - r_s.sim_time_s  # a converged run stops before its duration
            out[label]["whole"].append((sim / w, sim / c))
            out[label]["marginal"].append((more / max(w - w_s, 1e-9), more / max(c - c_s, 1e-9)))
            out[label]["result"] = r
    return out


def _range(values) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.2f}x" if len(values) == 1 else f"{lo:.2f}-{hi:.2f}x"


def print_stages(st: dict, n: int) -> None:
    print(f"per frame over {n} poses, ms: wall median / wall 90th percentile / CPU median (this process)")
    for name in LOOKS:
        print(f" look region {name}:")
        for k, (med, p90, c) in st[name].items():
            print(f"  {k:15s} {med:7.2f} / {p90:7.2f} / {c:7.2f}")
        total, cpu_total = sum(v[0] for v in st[name].values()), sum(v[2] for v in st[name].values())
        print(f"  {'total':15s} {total:7.2f} wall, {cpu_total:.2f} CPU (the control period is 40 ms)")


def print_rates(rates: dict, duration: float, repeat: int) -> None:
    print(f"loop real-time factors, ideal corrected/constant, {duration:g} s at 40 ms, {repeat} run(s): wall (CPU)")
    print("  (simulated time / time of the simulate call; marginal: against a run of a tenth of the duration)")
    for label, v in rates.items():
        r = v["result"]
        extra = ""
        if "lost_frames" in r.extra:
            extra = (f"; lost frames {r.extra['lost_frames']}, detection RMS {r.extra['detection_rms_px']:.4f} px, "
                     f"max {r.extra['detection_max_px']:.4f} px")  # fmt: skip
        whole = f"{_range([x[0] for x in v['whole']])} ({_range([x[1] for x in v['whole']])})"
        print(
            f"  {label:20s} {r.sim_time_s:5.2f} s simulated, whole {whole}, "
            f"marginal {_range([x[0] for x in v['marginal']])} ({_range([x[1] for x in v['marginal']])}); "
            f"{r.reason}{extra}"
        )
    ref = min(x[0] for x in rates["analytic"]["whole"])
    for label in ("rendered, epipolar", "rendered, full"):
        best = max(x[0] for x in rates[label]["whole"])
        print(f"  analytic / {label}: {ref / best:.0f}x faster (best whole runs)")


def print_sweeps() -> None:
    for look in LOOKS:
        for kind in KINDS:
            sc = load_scenario("ideal")
            sc.sensing.look_region = look
            s = accuracy_sweep(sc, 50, kind, seed=1).stats()
            print(
                f"accuracy sweep, 50 poses, {look:8s} {kind:10s}: RMS {s['rms_px']:.3f} px, max {s['max_px']:.3f} px, "
                f"identification correct {100 * s['identification_correct']:.0f} %, swapped {s['swapped']}, "
                f"frames with a rejected blob {s['rejected_frames']}"
            )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--duration", type=float, default=30.0)
    ap.add_argument("--repeat", type=int, default=3, help="runs of each loop (min-max quoted)")
    ap.add_argument("--no-sweep", action="store_true", help="skip the accuracy sweeps")
    ap.add_argument("--quick", action="store_true", help="5 frames, 2 s, one run, no sweep")
    args = ap.parse_args(argv)
    if args.quick:
        args.frames, args.duration, args.repeat, args.no_sweep = 5, 2.0, 1, True
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    print_stages(stage_times(args.frames), args.frames)
    print_rates(loop_rates(args.duration, args.repeat), args.duration, args.repeat)
    if not args.no_sweep:
        print_sweeps()
    print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
