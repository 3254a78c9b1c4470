"""Sensing from images: rendering the spots with Drake, image formation, spot detection and identification.

Entry points (docs/sensing.md):

* ``render.FrameRenderer(scenario).render(X_WC, t=0.0)`` -> the formed (H, W) uint8 frame of the free-camera
  scene (``formed=False``: the raw RGBA rendering); ``render.camera_info`` fixes the pixel convention.
* ``detect.detect(image, identify.EpipolarModel(sensor, depth_range), sensing)`` (``sensor`` a
  ptp_drake.sensor.Sensor) -> ``SpotDetection`` with ``pixels`` (N, 2 for the sensor's N lasers, four for the
  paper's cross; OpenCV convention, NaN where not found) and ``valid`` (N,); ``EpipolarModel.from_scenario``
  takes the scenario's cross and estimated intrinsics.
* ``diagrams.AddRenderedSensing`` puts renderer, formation and detector in a servo diagram
  (``--sensing rendered``); ``loop.SpotSensor`` holds the lost-spot policy.

Modules import Drake and OpenCV; this package's ``__init__`` imports nothing.
"""
