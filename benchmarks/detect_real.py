"""The detector on frames made outside the project: counts per condition and the time per frame.

Frames of tests/real_scenes.py (numpy and OpenCV, never the renderer; scenario ``coarse``, its ideal model: the
scenario's cross with the estimated intrinsics, 3 % off), ``--frames`` per condition: clean, texture4, texture8
(blotchy texture of std 4 and 8 grey levels), rgb and jpeg420 (a red laser in colour frames, JPEG quality 90 with
4:2:0 chroma subsampling; each with the channels red, red-excess and gray), dim (peaks 30-60 grey levels),
defocus (2.5 px) and border (one spot's centre 1.5 px from the edge). Per condition: the spots found, missing and
ambiguous, the ones found more than 1 px from their truth (``wrong``), the RMS and max error of the found ones,
and the time of detect() (detection and identification) per frame, median and 90th percentile, on whole frames
and on the windows around the epipolar segments (look.look_windows, the rendered loop's), with the frames per
second of the median. The machine may be shared: beside each time, its ratio to one whole-frame 31 px top-hat
(cv2.morphologyEx, the detector's first step; the fastest of three) timed on the same frames in the same run.

    PYTHONPATH=. python benchmarks/detect_real.py [--frames 20]
    PYTHONPATH=. python benchmarks/detect_real.py --quick   # 3 frames per condition
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from real_scenes import CONDITIONS, make_frame  # noqa: E402

from ptp_drake.config import load_scenario  # noqa: E402
from ptp_drake.sensing.detect import BACKGROUND_KERNEL, detect, to_channel  # noqa: E402
from ptp_drake.sensing.identify import EpipolarModel  # noqa: E402
from ptp_drake.sensing.look import look_windows  # noqa: E402

COLOUR = ("rgb", "jpeg420")
CHANNELS = ("red", "red-excess", "gray")


def run(condition: str, channel: str | None, n: int, sc, model, mask) -> dict:
    """Counts, errors and times (ms) of n frames of one condition."""
    counts = {"ok": 0, "missing": 0, "ambiguous": 0, "wrong": 0}
    errors, t_full, t_look, t_top = [], [], [], []
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (BACKGROUND_KERNEL, BACKGROUND_KERNEL))
    for seed in range(n):
        img, px = make_frame(condition, seed, sc.name)
        grey = to_channel(img, channel or "gray")
        reps = []
        for _ in range(3):  # the fastest of three: the baseline, not its noise
            t = time.perf_counter()
            cv2.morphologyEx(grey, cv2.MORPH_TOPHAT, kernel)
            reps.append(1e3 * (time.perf_counter() - t))
        t_top.append(min(reps))
        t0 = time.perf_counter()
        det = detect(img, model, sc.sensing, channel=channel)
        t1 = time.perf_counter()
        detect(img, model, sc.sensing, channel=channel, look=mask)
        t2 = time.perf_counter()
        t_full.append(1e3 * (t1 - t0))
        t_look.append(1e3 * (t2 - t1))
        for i, status in enumerate(det.identification.status):
            counts[status] += 1
            if det.valid[i]:
                e = float(np.linalg.norm(det.pixels[i] - px[i]))
                errors.append(e)
                counts["wrong"] += e > 1.0
    err = np.array(errors)
    return {
        **counts,
        "rms": float(np.sqrt(np.mean(err**2))) if err.size else float("nan"),
        "max": float(err.max()) if err.size else float("nan"),
        "full": (float(np.median(t_full)), float(np.percentile(t_full, 90))),
        "look": (float(np.median(t_look)), float(np.percentile(t_look, 90))),
        "top": float(np.median(t_top)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20, help="frames per condition")
    ap.add_argument("--quick", action="store_true", help="3 frames per condition")
    args = ap.parse_args()
    n = 3 if args.quick else args.frames
    sc = load_scenario("coarse")
    model = EpipolarModel.from_scenario(sc)
    look = look_windows(model, sc.sensing, sc.intrinsics)
    mask = None if look.full else look.mask()
    print(f"coarse, ideal model, plane tolerance {sc.sensing.plane_tolerance_px:g} px, {n} frames per condition, "
          f"windows {100 * look.fraction():.0f} % of the image")  # fmt: skip
    print(f"{'condition':10s} {'channel':11s} {'ok':>4s} {'miss':>4s} {'amb':>4s} {'wrong':>5s} {'rms px':>7s} "
          f"{'max px':>7s} {'whole ms p50/p90':>17s} {'windows ms p50/p90':>19s} {'p90 / top-hat':>14s} "
          f"{'frames/s':>9s}")  # fmt: skip
    for condition in CONDITIONS:
        for channel in CHANNELS if condition in COLOUR else (None,):
            r = run(condition, channel, n, sc, model, mask)
            print(
                f"{condition:10s} {channel or 'grey':11s} {r['ok']:4d} {r['missing']:4d} {r['ambiguous']:4d} "
                f"{r['wrong']:5d} {r['rms']:7.3f} {r['max']:7.2f} {r['full'][0]:8.1f} /{r['full'][1]:6.1f}  "
                f"{r['look'][0]:9.1f} /{r['look'][1]:6.1f}  {r['full'][1] / r['top']:5.1f}x /{r['look'][1] / r['top']:5.1f}x "
                f"{1e3 / r['look'][0]:6.0f} frames/s"
            )


if __name__ == "__main__":
    main()
