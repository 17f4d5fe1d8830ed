"""The one frame rate of the project: INTERACTION's trackfiles are 10 Hz, and the recording,
the samples, the warnings and the closed loop (0.1 s SUMO steps) all use it."""

FPS = 10  # frames per second
FRAME_S = 1.0 / FPS  # seconds per frame
FRAME_MS = 1000 // FPS  # milliseconds per frame (the trackfiles' timestamp_ms step)
