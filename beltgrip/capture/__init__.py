"""RealSense D405 capture: colour and aligned depth frames as bus messages.

Layers, so that only one module touches the SDK:

- `settings`: the node's parameters (`CaptureSettings`), resolved against hand.toml.
- `timing`: pure stamp and sequence logic (device clock -> bus time, frame number -> seq).
- `frames`: pure message building (Image, CameraInfo, the camera pose in the hand frame)
  and colour/depth pairing.
- `realsense`: the pyrealsense2 layer (device, .bag playback, software device), imported
  lazily: `import beltgrip.capture` never loads pyrealsense2 or libusb.
- `synthetic`: a `rs.software_device` that looks like a D405 (tests, benchmarks, demo bags).
"""
