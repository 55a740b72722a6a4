"""Type stubs of the native extension `dkslam._dkslam` (PyO3). Use the wrappers in `dkslam`,
`dkslam.datasets` and `dkslam.eval`; `Camera` is re-exported as `dkslam.Camera`."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

_Path = Union[str, PathLike[str]]
_PoseLists = Tuple[List[int], List[List[float]]]
_Trajectory = Union[_Path, Tuple[Sequence[int], Sequence[Sequence[float]]]]

__version__: str

class Camera:
    """A pinhole camera, optionally with radial-tangential distortion (k1, k2, p1, p2, k3)."""

    def __init__(
        self,
        fx: float,
        fy: float,
        cx: float,
        cy: float,
        width: int,
        height: int,
        distortion: Optional[Tuple[float, float, float, float, float]] = None,
    ) -> None: ...
    @staticmethod
    def from_kitti(path: _Path, width: int, height: int) -> "Camera":
        """The `P0:` row of a KITTI odometry `calib.txt`, with the image size."""
    @staticmethod
    def from_euroc(path: _Path) -> "Camera":
        """A EuRoC MAV `cam0/sensor.yaml`."""
    @staticmethod
    def from_orbslam3(path: _Path) -> "Camera":
        """The camera of an ORB-SLAM3 settings file (PinHole only)."""
    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def distortion(self) -> Optional[Tuple[float, float, float, float, float]]: ...

class RawReport:
    index: int
    timestamp_ns: int
    state: str
    reason: Optional[str]
    pose: Optional[List[float]]
    keypoints: bytes
    tracked: int
    keyframe: Optional[int]
    loop_closed: bool
    map_keyframes: int
    map_landmarks: int
    times_ms: List[Tuple[str, float]]
    coarse_verdict: Optional[str]
    coarse: Optional[List[Tuple[str, float]]]

class NativeSlam:
    def __init__(
        self,
        camera: Camera,
        config_path: Optional[_Path] = None,
        config_json: Optional[str] = None,
    ) -> None: ...
    @staticmethod
    def load_map(
        path: _Path, config_path: Optional[_Path] = None, config_json: Optional[str] = None
    ) -> "NativeSlam": ...
    @staticmethod
    def localize_in(
        path: _Path,
        camera: Camera,
        config_path: Optional[_Path] = None,
        config_json: Optional[str] = None,
    ) -> "NativeSlam": ...
    def process(self, data: bytes, width: int, height: int, t_ns: int) -> RawReport: ...
    def trajectory(self) -> _PoseLists: ...
    def keyframe_trajectory(self) -> _PoseLists: ...
    def save_trajectory(self, path: _Path, format: str) -> None: ...
    def save_map(self, path: _Path) -> None: ...
    @property
    def frames(self) -> int: ...
    @property
    def extractor(self) -> str: ...
    @property
    def camera(self) -> Camera: ...
    def map_counts(self) -> Tuple[int, int, int, int]: ...

class NativeAsyncSlam:
    def __init__(
        self,
        camera: Camera,
        config_path: Optional[_Path] = None,
        config_json: Optional[str] = None,
    ) -> None: ...
    def submit(self, data: bytes, width: int, height: int, t_ns: int) -> None: ...
    def recv(self) -> Optional[RawReport]: ...
    def try_recv(self) -> Optional[RawReport]: ...
    @property
    def pending(self) -> int: ...
    def finish(self) -> Tuple[NativeSlam, List[RawReport]]: ...

class NativeDataset:
    def __init__(self, kind: str, path: _Path, camera: Optional[Camera] = None) -> None: ...
    @staticmethod
    def synthetic(
        preset: str,
        frames: Optional[int] = None,
        width: int = 640,
        height: int = 480,
        seed: int = 1,
        speed: float = 1.0,
    ) -> "NativeDataset": ...
    def __len__(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def camera(self) -> Camera: ...
    def frame(self, i: int) -> Tuple[bytes, int, int, int]: ...
    def ground_truth(self) -> Optional[_PoseLists]: ...

def _config_toml(path: Optional[_Path] = None, json: Optional[str] = None) -> str: ...
def ate(
    gt: _Trajectory, est: _Trajectory, align: Optional[str] = "sim3", max_diff_s: float = 0.01
) -> Dict[str, Any]: ...
def rpe(
    gt: _Trajectory,
    est: _Trajectory,
    delta: float = 1.0,
    delta_unit: str = "f",
    align: Optional[str] = None,
    all_pairs: bool = False,
    max_diff_s: float = 0.01,
) -> Dict[str, Dict[str, float]]: ...
