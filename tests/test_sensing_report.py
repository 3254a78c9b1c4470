"""The report's sensing section (report/sensing.py), quick settings."""

import json

from ptp_drake.report.config import ReproduceConfig, check_out_dir
from ptp_drake.report.sensing import sensing_section, sensing_units


def test_sensing_section_quick(tmp_path):
    cfg = ReproduceConfig(out=tmp_path, quick=True, quick_duration=0.4, quiet=True)
    check_out_dir(tmp_path)
    sec = sensing_section(cfg)
    assert sensing_units(cfg) == 4 and sec.key == "sensing"
    assert [f.file for f in sec.figures] == [
        "fig/sensing_frame_initial.png",
        "fig/sensing_frame_desired.png",
        "fig/sensing_runs.png",
    ]
    for f in sec.figures:
        assert (tmp_path / f.file).stat().st_size > 1000
    frames = sec.data["frames"]
    assert all(s == "ok" for fr in frames for s in fr["status"])
    assert max(e for fr in frames for e in fr["error_px"]) <= 0.3
    (run,) = sec.data["runs"]
    assert run["lost_frames"] == 0 and run["max_abs_de"] < 0.05
    json.dumps(sec.data, allow_nan=False)  # results.json material: finite numbers only
