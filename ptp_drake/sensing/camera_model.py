"""Constants of the rendered camera shared by the renderer (render.py) and the windowed camera (look.py)."""

#: Drake's continuous pixel coordinate minus the project's (OpenCV) one: Drake's pixel centres are at
#: half-integers. Used in camera_info and in the windows' cropped cameras.
DRAKE_PIXEL_OFFSET = 0.5
#: Name of the render engine added to the scene graph.
RENDERER_NAME = "ptp_vtk"
#: Clipping range of the camera (m): the near plane clears the lens and laser-cross models of the arm.
CLIPPING = (0.05, 20.0)
