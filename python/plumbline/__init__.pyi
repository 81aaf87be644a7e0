"""Type stubs of plumbline (the Rust extension plumbline._plumbline)."""

import os
import pathlib
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union, final

import numpy as np
import numpy.typing as npt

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

__version__: str

_Frame = Union[npt.NDArray[np.uint8], npt.NDArray[np.uint16]]
"""uint8 or uint16, shape (H, W) or (H, W, C) with C = 1 (gray), 2 (gray+alpha), 3 (RGB), 4 (RGBA),
C-contiguous."""

@final
class Camera:
    """A camera: intrinsics and lens model, as the command-line tool's camera files hold them."""

    @staticmethod
    def load(path: Union[str, os.PathLike[str]]) -> "Camera":
        """Reads a camera file (JSON: width, height, fx, fy, cx, cy, distortion)."""
    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "Camera":
        """A camera from a dict with the camera file's keys."""
    def to_dict(self) -> dict:
        """The camera as a dict with the camera file's keys."""
    def save(self, path: Union[str, os.PathLike[str]]) -> None:
        """Writes the camera file (the command-line tool's JSON), whole or not at all."""
    @property
    def width(self) -> int:
        """Image width, pixels."""
    @property
    def height(self) -> int:
        """Image height, pixels."""
    @property
    def K(self) -> npt.NDArray[np.float64]:
        """The intrinsic matrix (3, 3)."""

@final
class Calibration:
    """A mounting calibration: the rotation R_ic (camera -> inclinometer) and its covariance."""

    @staticmethod
    def load(path: Union[str, os.PathLike[str]]) -> "Calibration":
        """Reads a calibration file (from `plumbline calibrate`, or any JSON with an "R_ic" key)."""
    @staticmethod
    def from_matrix(R_ic: npt.ArrayLike) -> "Calibration":
        """A calibration from a (3, 3) rotation, checked and re-orthonormalised as a file's is."""
    @staticmethod
    def from_dict(d: Dict[str, Any]) -> "Calibration":
        """A calibration from a dict with the calibration file's keys (R_ic may be an array)."""
    def to_dict(self) -> dict:
        """The calibration as a dict with its file's keys (`calibrate`'s whole report for a fit)."""
    def save(self, path: Union[str, os.PathLike[str]]) -> None:
        """Writes the calibration file that `plumbline correct` reads, whole or not at all."""
    @property
    def R_ic(self) -> npt.NDArray[np.float64]:
        """The rotation (3, 3): X_i = R_ic X_c (the paper's eq. 1)."""
    @property
    def covariance_rad2(self) -> Optional[npt.NDArray[np.float64]]:
        """Covariance (3, 3) of the rotation error, rad^2, or None when unknown."""
    @property
    def sigma_px(self) -> Optional[float]:
        """Estimated endpoint noise of the fit, pixels (None unless fitted by `calibrate`, here or
        by the command-line tool, whose file holds it)."""
    @property
    def lines_used(self) -> Optional[int]:
        """Lines the fit used (None unless fitted by `calibrate`, here or by the tool)."""

@final
class Corrector:
    """The levelling engine, opened once: undistortion and the levelling homography in one pass.
    Calls on one object from several threads take turns (each with an ``out`` array of its own);
    threads that level in parallel open one each. Pickles (reopened with the same arguments in the receiving process)."""

    def __new__(
        cls,
        camera: Camera,
        calibration: Calibration,
        backend: str = "auto",
        canvas: str = "same",
        max_megapixels: float = 100.0,
    ) -> "Corrector":
        """backend: "gpu", "cpu" or "auto" (the GPU when a hardware adapter opens, or a software one
        that WGPU_ADAPTER_NAME names, else the CPU); canvas:
        "same" (the input's size), "fit" (the whole levelled frame) or "crop" (the largest rectangle
        without empty pixels); max_megapixels: the largest canvas made, as the command line's
        --max-megapixels (a "fit" canvas of a tilted or wide-lens view is larger than its frame)."""
    @property
    def backend(self) -> str:
        """What levels the frames: "cpu" or the GPU adapter's name."""
    @property
    def fallback_reason(self) -> Optional[str]:
        """Why "auto" fell back to the CPU, or None."""
    @property
    def cpu_frames(self) -> int:
        """How many frames "auto" levelled on the CPU because the GPU could not hold them (a
        16-bit frame wider than the device's largest texture, turned by the levelling); "gpu"
        refuses them."""
    def homography(self, theta_deg: float, phi_deg: float) -> npt.NDArray[np.float64]:
        """The (3, 3) homography of a reading: undistorted input pixel -> output pixel."""
    def output_size(self, theta_deg: float, phi_deg: float) -> Tuple[int, int]:
        """The levelled frame's (width, height) for a reading."""
    def correct(
        self,
        frame: _Frame,
        theta_deg: float,
        phi_deg: float,
        out: Optional[_Frame] = None,
    ) -> _Frame:
        """Levels `frame` (the camera's size) for the reading; writes into `out` when given (the
        result's shape and dtype; returned) or into a new array. The frame is read in place and the
        GIL is released while the work runs."""

@final
class Detector:
    """Plumb-line detection, opened once (buffers and GPU kernels reused from frame to frame).
    Calls from several threads take turns; pickles as Corrector does."""

    def __new__(
        cls, camera: Camera, min_length: Optional[float] = None, backend: str = "auto"
    ) -> "Detector":
        """min_length: shortest line kept, pixels (the paper's D); None: the command line's
        default for the camera's frame size (60 px from a shorter side of 768 px on, in
        proportion below, never under 16)."""
    @property
    def backend(self) -> str:
        """What detects: "cpu" or the GPU adapter's name."""
    def detect(
        self,
        frame: _Frame,
        calibration: Optional[Calibration] = None,
        reading: Optional[Sequence[float]] = None,
    ) -> npt.NDArray[np.float64]:
        """The plumb lines as an (N, 4) float64 array of raw pixel endpoints x1, y1, x2, y2; with a
        calibration and a reading (theta_deg, phi_deg), sought about the predicted vertical
        vanishing point."""

def detect(
    frame: _Frame,
    camera: Camera,
    min_length: Optional[float] = None,
    calibration: Optional[Calibration] = None,
    reading: Optional[Sequence[float]] = None,
    backend: str = "auto",
) -> npt.NDArray[np.float64]:
    """`Detector(camera, min_length, backend).detect(frame, calibration, reading)`."""

_View = Union[
    Tuple[float, float, npt.ArrayLike],
    Tuple[str, float, float, npt.ArrayLike],
    List[Any],
]

def calibrate(
    camera: Camera,
    views: Sequence[_View],
    robust: bool = True,
) -> Calibration:
    """Fits R_ic from views, each (theta_deg, phi_deg, lines) or (name, theta_deg, phi_deg, lines)
    (as `read_observations` gives them), lines an (N, 4) array of raw pixel endpoints of plumb
    lines (as `detect` returns). `robust` (the command-line tool's default) rejects lines that are
    not plumb; False uses every line as given."""

def read_observations(
    path: Union[str, os.PathLike[str]],
) -> List[Tuple[str, float, float, npt.NDArray[np.float64]]]:
    """Reads an observations file (what `plumbline detect` writes) as views (name, theta_deg,
    phi_deg, lines), lines an (N, 4) float64 array: calibrate(camera, read_observations(path)) fits
    what `plumbline calibrate --observations path` fits."""

def write_observations(path: Union[str, os.PathLike[str]], views: Sequence[_View]) -> None:
    """Writes views (as calibrate takes them; one without a name is named "view i") as an
    observations file, atomically; views named twice are refused."""

def read_image(path: Union[str, os.PathLike[str]], max_megapixels: float = 100.0) -> _Frame:
    """Reads an image file (PNG, JPEG, TIFF, PNM) as an array, keeping its pixel type: (H, W) for
    gray, else (H, W, C). Damaged or truncated files are refused, never padded."""

IMAGE_EXTENSIONS: List[str]
"""The file extensions a batch takes as frames (lower case, no dot)."""

def batch_entries(folder: Union[str, os.PathLike[str]]) -> List[pathlib.Path]:
    """The entries of `folder` that a batch (`plumbline correct --input`) takes as frames, in its
    order: files with an image extension and entries of image formats plumbline does not read
    (which a batch names as failed where they have a reading), hidden names left out, in natural
    order (frame2 before frame10), as paths under `folder`."""

def read_readings(path: Union[str, os.PathLike[str]]) -> List[Tuple[str, float, float]]:
    """Reads a readings CSV keyed by image (image,theta,phi; decimal degrees or DMS) as a list of
    (image file name, theta_deg, phi_deg)."""

def write_image(
    path: Union[str, os.PathLike[str]],
    frame: _Frame,
    metadata_from: Optional[Union[str, os.PathLike[str]]] = None,
    upright: bool = True,
) -> None:
    """Writes a frame in the format its extension names (.png, .jpg, .tif, .pgm, .ppm, .pnm, .pam),
    whole or not at all, refusing a pixel type the format cannot hold. With metadata_from (the
    input file), the output carries its ICC profile and EXIF block where the format holds them,
    the EXIF made true of the frame (size, no thumbnail) and, where upright (a levelled frame),
    its orientation written as 1; path may not be that file."""
