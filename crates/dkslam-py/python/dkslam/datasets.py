"""Dataset readers: each yields `(image, t_ns)` pairs, the image a (height, width) uint8
array, and has the sequence's `camera` and `ground_truth`.

    seq = dkslam.datasets.kitti("sequences/06")     # image_0/, times.txt, calib.txt
    seq = dkslam.datasets.euroc("MH_01_easy")       # the folder holding mav0/ (or mav0/)
    seq = dkslam.datasets.tum("rgbd_dataset_freiburg1_xyz", camera=None)
    seq = dkslam.datasets.synthetic("room-orbit", frames=100)   # rendered, exact ground truth
"""

from __future__ import annotations

import os
from typing import Iterator, Optional, Tuple, Union

import numpy as np

from . import _dkslam
from ._dkslam import Camera

__all__ = ["Sequence", "euroc", "kitti", "synthetic", "tum"]

PathLike = Union[str, "os.PathLike[str]"]


class Sequence:
    """A dataset on disk, read frame by frame (images are decoded when reached)."""

    def __init__(self, kind: str, path: PathLike, camera: Optional[Camera] = None) -> None:
        self._native = _dkslam.NativeDataset(kind, os.fspath(path), camera)

    @classmethod
    def _of(cls, native: object) -> "Sequence":
        s = cls.__new__(cls)
        s._native = native
        return s

    @property
    def name(self) -> str:
        return self._native.name

    @property
    def camera(self) -> Camera:
        """The camera from the dataset's calibration."""
        return self._native.camera

    @property
    def ground_truth(self) -> Optional[Tuple[np.ndarray, np.ndarray]]:
        """`(timestamps_ns, world_from_cam poses (n, 4, 4))`, or None when the dataset has
        none. KITTI poses without times.txt carry their frame index as the timestamp."""
        gt = self._native.ground_truth()
        if gt is None:
            return None
        t, m = gt
        return np.asarray(t, dtype=np.int64), np.asarray(m, dtype=np.float64).reshape(-1, 4, 4)

    def __len__(self) -> int:
        return len(self._native)

    def __getitem__(self, i: int) -> Tuple[np.ndarray, int]:
        if i < 0:
            i += len(self)
        data, w, h, t_ns = self._native.frame(i)
        return np.frombuffer(data, dtype=np.uint8).reshape(h, w), t_ns

    def __iter__(self) -> Iterator[Tuple[np.ndarray, int]]:
        for i in range(len(self)):
            yield self[i]

    def __repr__(self) -> str:
        return f"dkslam.datasets.Sequence({self.name!r}, {len(self)} frames)"


def kitti(path: PathLike) -> Sequence:
    """A KITTI odometry sequence folder (image_0/, times.txt, calib.txt; poses.txt or
    ../../poses/NN.txt as ground truth when present)."""
    return Sequence("kitti", path)


def euroc(path: PathLike) -> Sequence:
    """A EuRoC MAV sequence (the folder holding mav0/, or mav0/ itself): cam0 images, its
    sensor.yaml, and the ground truth when present."""
    return Sequence("euroc", path)


def tum(path: PathLike, camera: Optional[Camera] = None) -> Sequence:
    """A TUM RGB-D sequence folder (rgb.txt, groundtruth.txt); the camera is the published
    freiburg1/2/3 calibration when the folder name says which, else it must be given."""
    return Sequence("tum", path, camera)


def synthetic(
    preset: str = "room-orbit",
    frames: Optional[int] = None,
    width: int = 640,
    height: int = 480,
    seed: int = 1,
    speed: float = 1.0,
) -> Sequence:
    """A sequence rendered in memory with exact ground truth, as `dkslam run --synthetic`
    renders it: room-orbit (twice round unless `frames` is given), city-loop, exposure-jump,
    fast-motion, pure-rotation, static, textureless-corridor."""
    return Sequence._of(_dkslam.NativeDataset.synthetic(preset, frames, width, height, seed, speed))
