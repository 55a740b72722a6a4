"""DK-SLAM monocular visual SLAM, driven from Python and numpy.

The SLAM itself is Rust (the `dkslam` workspace); this package hands it numpy images and
gives back numpy arrays. Every call that runs the SLAM releases the GIL, so other Python
threads (a camera reader, a viewer) go on meanwhile.

    import dkslam
    seq = dkslam.datasets.kitti("path/to/sequences/06")
    slam = dkslam.Slam(camera=seq.camera)
    for image, t_ns in seq:
        report = slam.process(image, t_ns)
        print(report.index, report.state, report.tracked)
    t_ns, poses = slam.trajectory()
    print(dkslam.eval.ate(seq.ground_truth, (t_ns, poses))["rmse"])

Errors from the Rust side keep their message: `ValueError` for bad input (a configuration
field, an image of the wrong size, dtype or layout, a calibration file that does not parse),
`OSError` for files that cannot be read or written, `RuntimeError` for the rest.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any, Dict, List, Mapping, Optional, Tuple, Union

import numpy as np

from . import _dkslam
from . import datasets, eval  # noqa: F401  (public submodules)
from ._dkslam import Camera

__all__ = [
    "AsyncSlam",
    "Camera",
    "FrameReport",
    "Slam",
    "datasets",
    "default_config",
    "eval",
]
__version__: str = _dkslam.__version__

ConfigLike = Union[None, Mapping[str, Any], str, "os.PathLike[str]"]
CameraLike = Union[Camera, Mapping[str, Any]]


def _config_args(config: ConfigLike) -> Dict[str, Any]:
    """The native constructor's configuration arguments for `config`."""
    if config is None:
        return {}
    if isinstance(config, Mapping):
        return {"config_json": json.dumps(config)}
    if isinstance(config, (str, os.PathLike)):
        return {"config_path": os.fspath(config)}
    raise TypeError(
        f"config: expected None, a dict or a TOML file path, got {type(config).__name__}"
    )


def _camera(camera: CameraLike) -> Camera:
    if isinstance(camera, Camera):
        return camera
    if isinstance(camera, Mapping):
        return Camera(**camera)
    raise TypeError(
        f"camera: expected dkslam.Camera or a dict of its fields, got {type(camera).__name__}"
    )


def default_config() -> str:
    """Every configuration field with its default, as TOML (what `dkslam config defaults`
    prints)."""
    return _dkslam._config_toml()


def _image_bytes(image: Any, camera: Camera) -> Tuple[bytes, int, int]:
    """Checks an image array and returns its bytes, width and height."""
    if not isinstance(image, np.ndarray):
        raise ValueError(
            f"image: expected a numpy.ndarray of uint8, got {type(image).__name__}"
        )
    if image.dtype != np.uint8:
        raise ValueError(
            f"image: dtype {image.dtype} (expected uint8; convert with image.astype(np.uint8) "
            "after scaling to 0-255)"
        )
    if image.ndim != 2:
        raise ValueError(
            f"image: shape {image.shape} (expected (height, width) grayscale; convert colour "
            "images first)"
        )
    if not image.flags.c_contiguous:
        raise ValueError(
            "image: not C-contiguous (a slice or a transpose?); pass np.ascontiguousarray(image)"
        )
    h, w = image.shape
    if (w, h) != (camera.width, camera.height):
        raise ValueError(
            f"image: {w}x{h} pixels, the camera is {camera.width}x{camera.height}"
        )
    return image.tobytes(), w, h


def _poses(lists: Tuple[List[int], List[List[float]]]) -> Tuple[np.ndarray, np.ndarray]:
    t, m = lists
    times = np.asarray(t, dtype=np.int64)
    poses = np.asarray(m, dtype=np.float64).reshape(-1, 4, 4)
    return times, poses


@dataclass(frozen=True)
class FrameReport:
    """What happened to one frame.

    Attributes:
        index: position in the input (0-based).
        timestamp_ns: the frame's timestamp.
        state: "not_initialised", "initialised", "ok" or "lost".
        reason: why the frame was not tracked (the Rust state's text), else None.
        pose: `world_from_cam` as a 4x4 float64 array when tracked, else None (the pose when
            the frame was tracked; `Slam.trajectory()` has it after later corrections).
        keypoints: (n, 2) float32 array of the keypoints extracted, level-0 pixels.
        tracked: map points matched (inliers).
        keyframe: the id of the keyframe made from this frame, else None.
        loop_closed: whether a loop was closed at this frame.
        map_keyframes, map_landmarks: the size of the current map after the frame.
        times_ms: the stage times (extract, init, coarse, fine, local_map, keyframe, loop,
            handover: the map's hand-over with the mapping thread, total), milliseconds.
        coarse: the coarse (photometric) stage's record when it ran, else None: `verdict`
            ("used", or why its pose was not: "too_few_points", "too_few_samples",
            "singular", "high_residual", "cost_not_reduced", "beyond_motion_model"), points,
            patches, iterations, cost_before/cost_after (mean Huber cost at the finest level),
            gain/bias (affine brightness), from_prediction_rot_deg/_trans (its move from the
            constant-velocity guess) and, on tracked frames, error_rot_deg/error_trans and
            prediction_error_rot_deg/_trans against the final pose (translation as a share of
            the frame's step), as in `dkslam run --coarse`'s coarse.csv.
    """

    index: int
    timestamp_ns: int
    state: str
    reason: Optional[str]
    pose: Optional[np.ndarray]
    keypoints: np.ndarray
    tracked: int
    keyframe: Optional[int]
    loop_closed: bool
    map_keyframes: int
    map_landmarks: int
    times_ms: Dict[str, float]
    coarse: Optional[Dict[str, Any]] = None

    @property
    def is_tracked(self) -> bool:
        """Whether the frame has a pose."""
        return self.state in ("ok", "initialised")

    @classmethod
    def _from_raw(cls, r: Any) -> "FrameReport":
        pose = None if r.pose is None else np.asarray(r.pose, dtype=np.float64).reshape(4, 4)
        kp = np.frombuffer(r.keypoints, dtype="<f4").reshape(-1, 2)
        return cls(
            index=r.index,
            timestamp_ns=r.timestamp_ns,
            state=r.state,
            reason=r.reason,
            pose=pose,
            keypoints=kp,
            tracked=r.tracked,
            keyframe=r.keyframe,
            loop_closed=r.loop_closed,
            map_keyframes=r.map_keyframes,
            map_landmarks=r.map_landmarks,
            times_ms=dict(r.times_ms),
            coarse=None
            if r.coarse_verdict is None
            else {"verdict": r.coarse_verdict, **dict(r.coarse)},
        )


class Slam:
    """The synchronous SLAM: `process` returns once the frame is tracked and mapped, so two
    runs on the same input give identical trajectories.

    Args:
        config: None (the defaults), a dict of configuration fields (nested as in
            `default_config()`, e.g. `{"tracker": {"coarse_stage": True}}`), or the path of a
            TOML configuration file.
        camera: a `dkslam.Camera` (or a dict of its fields); `dkslam.Camera.from_kitti`,
            `from_euroc` and `from_orbslam3` read calibration files.
    """

    def __init__(self, config: ConfigLike = None, *, camera: CameraLike) -> None:
        self._camera = _camera(camera)
        self._native = _dkslam.NativeSlam(self._camera, **_config_args(config))

    @classmethod
    def _wrap(cls, native: Any, camera: Camera) -> "Slam":
        s = cls.__new__(cls)
        s._camera = camera
        s._native = native
        return s

    @classmethod
    def load_map(
        cls, path: Union[str, "os.PathLike[str]"], config: ConfigLike = None
    ) -> "Slam":
        """Goes on mapping in a map saved by `save_map` (or `dkslam run`'s map.dkmap): the
        first frame is relocalised in it, new keyframes and loops extend it."""
        native = _dkslam.NativeSlam.load_map(os.fspath(path), **_config_args(config))
        return cls._wrap(native, native.camera)

    @classmethod
    def localize_in(
        cls,
        path: Union[str, "os.PathLike[str]"],
        config: ConfigLike = None,
        *,
        camera: CameraLike,
    ) -> "Slam":
        """Localisation only in a saved map: no new keyframes, no loop closing, poses in
        that map's frame."""
        cam = _camera(camera)
        native = _dkslam.NativeSlam.localize_in(os.fspath(path), cam, **_config_args(config))
        return cls._wrap(native, cam)

    @property
    def camera(self) -> Camera:
        return self._camera

    @property
    def frames(self) -> int:
        """Frames processed so far."""
        return self._native.frames

    @property
    def extractor(self) -> str:
        """The feature extractor's name."""
        return self._native.extractor

    def process(self, image: np.ndarray, t_ns: int) -> FrameReport:
        """Tracks one grayscale image: a C-contiguous uint8 array of shape (height, width)
        matching the camera; `t_ns` must increase from frame to frame."""
        data, w, h = _image_bytes(image, self._camera)
        return FrameReport._from_raw(self._native.process(data, w, h, int(t_ns)))

    def trajectory(self) -> Tuple[np.ndarray, np.ndarray]:
        """The current map's frames that have a pose, after every correction: timestamps
        (int64, ns) and `world_from_cam` poses, an (n, 4, 4) float64 array."""
        return _poses(self._native.trajectory())

    def keyframe_trajectory(self) -> Tuple[np.ndarray, np.ndarray]:
        """The keyframes' timestamps and poses, as `trajectory`."""
        return _poses(self._native.keyframe_trajectory())

    def save_trajectory(self, path: Union[str, "os.PathLike[str]"], format: str = "tum") -> None:
        """Writes the trajectory as `dkslam run` does: "tum" (timestamp tx ty tz qx qy qz qw)
        or "kitti" (12 numbers and the frame index)."""
        self._native.save_trajectory(os.fspath(path), format)

    def save_map(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Saves the map (keyframes, landmarks, BoW database) for `load_map`/`localize_in`."""
        self._native.save_map(os.fspath(path))

    def map_counts(self) -> Dict[str, int]:
        """Keyframes and landmarks of the current map, loops closed, maps given up."""
        k, l, loops, archived = self._native.map_counts()
        return {"keyframes": k, "landmarks": l, "loops": loops, "earlier_maps": archived}

    def __repr__(self) -> str:
        return f"dkslam.Slam(extractor={self.extractor!r}, frames={self.frames})"


class AsyncSlam:
    """The async SLAM: extraction, tracking and the global BA after a loop run on their own
    threads. `submit` hands a frame over (blocking while the input queue is full), `recv`
    waits for the next report, and `finish` waits for every frame and returns the
    synchronous `Slam` (map and trajectory) with the reports not received yet."""

    def __init__(self, config: ConfigLike = None, *, camera: CameraLike) -> None:
        self._camera = _camera(camera)
        self._native = _dkslam.NativeAsyncSlam(self._camera, **_config_args(config))

    def submit(self, image: np.ndarray, t_ns: int) -> None:
        data, w, h = _image_bytes(image, self._camera)
        self._native.submit(data, w, h, int(t_ns))

    def recv(self) -> Optional[FrameReport]:
        """The next report, waiting for it; None when no frame is pending."""
        r = self._native.recv()
        return None if r is None else FrameReport._from_raw(r)

    def try_recv(self) -> Optional[FrameReport]:
        """A report if one is ready, without waiting."""
        r = self._native.try_recv()
        return None if r is None else FrameReport._from_raw(r)

    @property
    def pending(self) -> int:
        """Frames submitted whose report has not been received."""
        return self._native.pending

    def finish(self) -> Tuple[Slam, List[FrameReport]]:
        native, rest = self._native.finish()
        return Slam._wrap(native, self._camera), [FrameReport._from_raw(r) for r in rest]
