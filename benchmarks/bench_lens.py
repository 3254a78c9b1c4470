"""Cost of the lens: the camera model's projection and undistortion, the rendered frame through the lens, the loop.

Four figures, each the minimum and maximum over ``--repeat`` repetitions (the machine may be shared):

* ``project`` + ``normalize`` of the four spots (the analytic loop's CameraProjection and FeatureExtractor), float
  and AutoDiffXd (what Linearize evaluates), with the test lens of tests/test_distortion.py and without;
* the lens maps of sensing/lens.py (computed once per camera) and one ``cv2.remap`` of a frame;
* a rendered frame (RenderEngineVtk, image formation): the pinhole camera's whole frame, and the lens's (the wider
  pinhole render remapped);
* the rendered loop (ideal, corrected, constant, 40 ms, ``--duration`` s): its real-time factor in wall time of the
  whole ``simulate`` call with the lens and without, on the epipolar windows and on whole frames.

    PYTHONPATH=. python benchmarks/bench_lens.py [--frames 30] [--duration 10] [--repeat 3]
    PYTHONPATH=. python benchmarks/bench_lens.py --quick   # 3 frames, 1 s, one repetition
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from pydrake.autodiffutils import InitializeAutoDiff

from ptp_drake.camera import normalize, project
from ptp_drake.config import Intrinsics, load_scenario
from ptp_drake.sensing.accuracy import sample_pose
from ptp_drake.sensing.lens import _key, _maps, distort_image, lens_maps
from ptp_drake.sensing.render import FrameRenderer
from ptp_drake.simulate import simulate

LENS = [-0.25, 0.08, 0.001, -0.0005, 0.0]


def _span(values) -> str:
    return f"{min(values):.3g}-{max(values):.3g}"


def _per_call(fun, n: int) -> float:
    t = time.perf_counter()
    for _ in range(n):
        fun()
    return (time.perf_counter() - t) / n


def model_costs(repeat: int) -> None:
    """project + normalize (us per call), float and AutoDiffXd, with and without the lens."""
    P = np.array([[0.07, 0.0, 0.6], [0.0, 0.07, 0.62], [-0.07, 0.0, 0.61], [0.0, -0.07, 0.59]])
    P_ad = InitializeAutoDiff(P.ravel()).reshape(4, 3)
    for name, intr in (("pinhole", Intrinsics()), ("lens", Intrinsics(distortion=LENS))):
        f = [1e6 * _per_call(lambda c=intr: normalize(c, project(c, P)), 2000) for _ in range(repeat)]
        a = [1e6 * _per_call(lambda c=intr: normalize(c, project(c, P_ad)), 100) for _ in range(repeat)]
        print(f"project + normalize, {name:7s}: float {_span(f)} us, AutoDiffXd (12 derivatives) {_span(a)} us")


def frame_costs(frames: int, repeat: int) -> None:
    """Lens maps (once), one remap, one rendered and formed frame with and without the lens (ms)."""
    lens = Intrinsics(distortion=LENS)
    maps = []
    for _ in range(repeat):
        _maps.cache_clear()
        t = time.perf_counter()
        lens_maps(lens)
        maps.append(1e3 * (time.perf_counter() - t))
    m = _maps(_key(lens))
    rgba = np.zeros((m.render.height, m.render.width, 4), np.uint8)
    remap = [1e3 * _per_call(lambda: distort_image(rgba, m), 20) for _ in range(repeat)]
    r = m.render
    print(f"lens maps (once per camera): {_span(maps)} ms; render {r.width}x{r.height} for 782x582; "
          f"remap {_span(remap)} ms")  # fmt: skip
    for name, d in (("pinhole", []), ("lens", LENS)):
        sc = load_scenario("ideal")
        sc.intrinsics.distortion = list(d)
        renderer = FrameRenderer(sc)
        rng = np.random.default_rng(0)
        renderer.render(sample_pose(sc, rng))  # warm-up
        per = []
        for _ in range(repeat):
            poses = [sample_pose(sc, rng) for _ in range(frames)]
            t = time.perf_counter()
            for k, X in enumerate(poses):
                renderer.render(X, 0.04 * (k + 1))
            per.append(1e3 * (time.perf_counter() - t) / frames)
        print(f"rendered + formed frame, {name:7s} (whole frame): {_span(per)} ms")


def loop_costs(duration: float, repeat: int) -> None:
    """Real-time factor (simulated / wall s) of the rendered loop with and without the lens."""
    for name, d, region in (("pinhole, windows", [], "epipolar"), ("pinhole, whole", [], "full"),
                            ("lens, windows", LENS, "epipolar"), ("lens, whole", LENS, "full")):  # fmt: skip
        rtf = []
        for _ in range(repeat):
            sc = load_scenario("ideal")
            sc.duration, sc.intrinsics.distortion, sc.sensing.look_region = duration, list(d), region
            t = time.perf_counter()
            simulate(sc, "corrected", "constant", sensing="rendered")
            rtf.append(duration / (time.perf_counter() - t))
        print(f"rendered loop, {name:16s}: {_span(rtf)}x real time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="3 frames, 1 s, one repetition")
    a = ap.parse_args()
    if a.quick:
        a.frames, a.duration, a.repeat = 3, 1.0, 1
    model_costs(a.repeat)
    frame_costs(a.frames, a.repeat)
    loop_costs(a.duration, a.repeat)


if __name__ == "__main__":
    main()
