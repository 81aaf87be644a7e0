"""plumbline: level tilted camera frames from an inclinometer and plumb lines.

numpy frames in and out: ``Corrector(camera, calibration).correct(frame, theta_deg, phi_deg)``
undistorts and levels a uint8 or uint16 frame of shape (H, W) or (H, W, C) in one pass, on the GPU
or the CPU, reading the array in place and releasing the GIL while it works. ``detect`` finds plumb
lines and ``calibrate`` fits the mounting rotation R_ic from them. See the README's "Python" section.
"""

from ._plumbline import (
    IMAGE_EXTENSIONS,
    Calibration,
    Camera,
    Corrector,
    Detector,
    __version__,
    batch_entries,
    calibrate,
    detect,
    read_image,
    read_observations,
    read_readings,
    write_image,
    write_observations,
)

__all__ = [
    "IMAGE_EXTENSIONS",
    "Calibration",
    "Camera",
    "Corrector",
    "Detector",
    "__version__",
    "batch_entries",
    "calibrate",
    "detect",
    "read_image",
    "read_observations",
    "read_readings",
    "write_image",
    "write_observations",
]
