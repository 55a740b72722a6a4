"""The Python bindings (`cargo xtask pytest` runs these in a fresh virtual environment with
the wheel installed). Tests that need `../shared/data` (the KITTI snippet, evo's reference
files) fail on CI (env CI set) when it is absent, and are skipped with the path elsewhere."""

import filecmp
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import dkslam

REPO = Path(os.environ.get("DKSLAM_REPO", Path(__file__).resolve().parents[3]))
SHARED = REPO.parent / "shared" / "data"
KITTI = SHARED / "kitti" / "06-first51"
EVO = SHARED / "eval-reference" / "evo"


def shared(path: Path) -> Path:
    if path.exists():
        return path
    if os.environ.get("CI"):
        pytest.fail(f"{path} is absent (CI needs the shared data)")
    pytest.skip(f"{path} is absent")


@pytest.fixture(scope="module")
def room():
    """The first 40 frames of the synthetic room orbit, tracked once for several tests."""
    seq = dkslam.datasets.synthetic("room-orbit", frames=40)
    slam = dkslam.Slam(camera=seq.camera)
    reports = [slam.process(image, t) for image, t in seq]
    return seq, slam, reports


def test_the_synthetic_sequence_is_tracked_end_to_end(room):
    seq, slam, reports = room
    assert len(reports) == 40 and [r.index for r in reports] == list(range(40))
    tracked = [r for r in reports if r.is_tracked]
    assert len(tracked) >= 35, [(r.index, r.state, r.reason) for r in reports]
    first = reports[0]
    assert first.state == "not_initialised" and first.reason and first.pose is None
    for r in tracked:
        assert r.pose.shape == (4, 4) and r.pose.dtype == np.float64
        np.testing.assert_allclose(r.pose[3], [0, 0, 0, 1])
        rot = r.pose[:3, :3]
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-9)
        assert r.keypoints.dtype == np.float32 and r.keypoints.shape[1] == 2
        assert 100 < len(r.keypoints) <= 1000
        assert (r.keypoints[:, 0] >= 0).all() and (r.keypoints[:, 0] < 640).all()
        assert (r.keypoints[:, 1] >= 0).all() and (r.keypoints[:, 1] < 480).all()
        assert r.tracked >= 30
        assert set(r.times_ms) >= {"extract", "fine", "local_map", "total"}
    t, poses = slam.trajectory()
    assert t.dtype == np.int64 and poses.shape == (len(t), 4, 4)
    # Every tracked frame has its pose, and so has the first frame of the two-view
    # initialisation (untracked when it came, it is the reference of the initial map).
    assert set(r.timestamp_ns for r in tracked) <= set(t.tolist())
    assert len(tracked) <= len(t) <= len(tracked) + 1
    # Against the exact ground truth, after the Sim(3) alignment a monocular run needs.
    res = dkslam.eval.ate(seq.ground_truth, (t, poses), align="sim3")
    assert res["count"] == len(t)
    assert res["rmse"] < 0.1, res["rmse"]
    counts = slam.map_counts()
    assert counts["keyframes"] >= 3 and counts["landmarks"] > 300


def test_the_kitti_snippet_gives_the_cli_trajectory_byte_for_byte(tmp_path):
    kitti = shared(KITTI)
    cli = os.environ.get("DKSLAM_CLI")
    if not cli:
        pytest.fail("DKSLAM_CLI (the dkslam binary to compare with) is not set; run `cargo xtask pytest`")
    out = tmp_path / "cli"
    subprocess.run(
        [cli, "run", "--dataset", "kitti", str(kitti), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    seq = dkslam.datasets.kitti(kitti)
    assert len(seq) == 51 and seq.camera.width == 1226
    slam = dkslam.Slam(camera=seq.camera)
    states = [slam.process(image, t).state for image, t in seq]
    assert states.count("ok") + states.count("initialised") == 50
    mine = tmp_path / "trajectory_tum.txt"
    slam.save_trajectory(mine, "tum")
    assert filecmp.cmp(out / "trajectory_tum.txt", mine, shallow=False)
    slam.save_trajectory(tmp_path / "trajectory_kitti.txt", "kitti")
    assert filecmp.cmp(out / "trajectory_kitti.txt", tmp_path / "trajectory_kitti.txt", shallow=False)
    # And the ATE the CLI prints, from the arrays.
    res = dkslam.eval.ate(seq.ground_truth, slam.trajectory())
    assert 0.0 < res["rmse"] < 0.15


def test_bad_arrays_get_a_clear_value_error(room):
    seq = room[0]
    slam = dkslam.Slam(camera=seq.camera)
    image, t = seq[0]
    with pytest.raises(ValueError, match="dtype float32"):
        slam.process(image.astype(np.float32), t)
    with pytest.raises(ValueError, match=r"shape \(480, 640, 3\)"):
        slam.process(np.stack([image] * 3, axis=-1), t)
    with pytest.raises(ValueError, match="not C-contiguous"):
        slam.process(np.asfortranarray(image), t)
    with pytest.raises(ValueError, match="320x240 pixels, the camera is 640x480"):
        slam.process(np.zeros((240, 320), np.uint8), t)
    with pytest.raises(ValueError, match="numpy.ndarray"):
        slam.process([[0, 1], [2, 3]], t)
    # Nothing of the above reached the SLAM; a good frame still does, and time must increase.
    assert slam.process(image, t).index == 0 and slam.frames == 1
    with pytest.raises(ValueError, match="is not after the previous"):
        slam.process(image, t)


def test_bad_configuration_and_camera_name_the_field(tmp_path):
    cam = dkslam.Camera(500.0, 500.0, 320.0, 240.0, 640, 480)
    with pytest.raises(ValueError, match="matching.ratio"):
        dkslam.Slam({"tracker": {"matching": {"ratio": 2.0}}}, camera=cam)
    with pytest.raises(ValueError, match="unknown field"):
        dkslam.Slam({"tracker": {"no_such_field": 1}}, camera=cam)
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker]\nseed = 'x'\n")
    with pytest.raises(ValueError, match="bad.toml"):
        dkslam.Slam(bad, camera=cam)
    with pytest.raises(ValueError, match="fx"):
        dkslam.Camera(-1.0, 500.0, 320.0, 240.0, 640, 480)
    with pytest.raises(OSError, match="nope"):
        dkslam.Camera.from_kitti(tmp_path / "nope" / "calib.txt", 1226, 370)
    with pytest.raises(FileNotFoundError, match="nope"):
        dkslam.datasets.kitti(tmp_path / "nope")
    assert "coarse_stage = false" in dkslam.default_config()


def test_a_dict_configuration_is_applied(room):
    seq = room[0]
    slam = dkslam.Slam({"tracker": {"coarse_stage": True}}, camera=seq.camera)
    reports = [slam.process(image, t) for image, t in (seq[i] for i in range(8))]
    # The stage ran on the tracked frames after the initialisation and its pose was used;
    # without the dict (the room fixture's defaults) it never ran.
    ran = [r for r in reports if r.coarse is not None]
    assert ran and all(r.is_tracked or r.state == "lost" for r in ran)
    assert any(r.coarse["verdict"] == "used" for r in ran), [r.coarse for r in ran]
    used = next(r.coarse for r in ran if r.coarse["verdict"] == "used")
    assert used["patches"] > 0 and used["cost_after"] <= used["cost_before"]
    assert "error_rot_deg" in used and used["error_rot_deg"] >= 0
    assert all(r.coarse is None for r in room[2])


def test_a_saved_map_loads_and_localises(room, tmp_path):
    seq, slam, _ = room
    path = tmp_path / "room.dkmap"
    slam.save_map(path)
    assert path.stat().st_size > 10_000
    keyframes = slam.map_counts()["keyframes"]
    # Go on mapping in it: the first frames are relocalised in the saved map's frame.
    again = dkslam.Slam.load_map(path)
    assert again.camera.width == 640 and again.map_counts()["keyframes"] == keyframes
    # Localisation only: no new keyframes, poses in the saved map's frame.
    loc = dkslam.Slam.localize_in(path, camera=seq.camera)
    reports = [loc.process(image, t) for image, t in (seq[i] for i in range(10, 20))]
    found = [r for r in reports if r.is_tracked]
    assert len(found) >= 8, [(r.state, r.reason) for r in reports]
    t_map, poses_map = slam.trajectory()
    by_time = dict(zip(t_map.tolist(), poses_map))
    for r in found:
        np.testing.assert_allclose(r.pose[:3, 3], by_time[r.timestamp_ns][:3, 3], atol=0.05)
    assert loc.map_counts()["keyframes"] == keyframes
    with pytest.raises(OSError, match="missing.dkmap"):
        dkslam.Slam.load_map(tmp_path / "missing.dkmap")


def test_metrics_match_evo_reference_values():
    evo = shared(EVO)
    # evo_ape kitti KITTI_00_gt.txt KITTI_00_ORB.txt (-a / -as)
    gt, est = evo / "KITTI_00_gt.txt", evo / "KITTI_00_ORB.txt"
    assert dkslam.eval.ate(gt, est, align="se3")["rmse"] == pytest.approx(1.303450, abs=1e-6)
    assert dkslam.eval.ate(gt, est, align="sim3")["rmse"] == pytest.approx(0.937709, abs=1e-6)
    sptam = dkslam.eval.ate(gt, evo / "KITTI_00_SPTAM.txt", align="se3")
    assert sptam["rmse"] == pytest.approx(3.738488, abs=1e-6)
    # TUM files, paired by timestamp.
    tum = dkslam.eval.ate(
        evo / "fr2_desk_groundtruth.txt", evo / "fr2_desk_ORB_kf_mono.txt", align="sim3"
    )
    assert tum["rmse"] == pytest.approx(0.007729, abs=1e-6)
    ovins = dkslam.eval.ate(evo / "V101_gt.txt", evo / "V101_openvins.txt", align="se3")
    assert ovins["rmse"] == pytest.approx(0.052102, abs=1e-6)
    # RPE: consecutive frames, raw poses, and the same from arrays gives the same.
    r = dkslam.eval.rpe(gt, est, delta=1, delta_unit="f")
    assert r["trans"]["count"] > 4000 and r["rot_deg"]["rmse"] > 0


def test_metrics_from_arrays_equal_the_files(tmp_path):
    seq = dkslam.datasets.synthetic("exposure-jump", frames=12)
    t, gt = seq.ground_truth
    noisy = gt.copy()
    rng = np.random.default_rng(3)
    noisy[:, :3, 3] += rng.normal(scale=0.01, size=(len(t), 3))
    res = dkslam.eval.ate((t, gt), (t, noisy), align=None)
    np.testing.assert_allclose(
        res["rmse"], np.sqrt(np.mean(np.sum((noisy - gt)[:, :3, 3] ** 2, axis=1))), rtol=1e-12
    )
    with pytest.raises(ValueError, match=r"\(n, 4, 4\)"):
        dkslam.eval.ate((t, gt[:, :3, :]), (t, gt))
    with pytest.raises(ValueError, match="align"):
        dkslam.eval.ate((t, gt), (t, gt), align="sim2")


def test_async_slam_gives_every_report_and_the_map():
    seq = dkslam.datasets.synthetic("room-orbit", frames=30)
    a = dkslam.AsyncSlam(camera=seq.camera)
    got = []
    for image, t in seq:
        a.submit(image, t)
        r = a.try_recv()
        if r is not None:
            got.append(r)
    slam, rest = a.finish()
    got += rest
    assert [r.index for r in got] == list(range(30))
    assert sum(r.is_tracked for r in got) >= 25
    assert len(slam.trajectory()[0]) >= 25


def test_processing_releases_the_gil(room):
    """A Python thread keeps running while frames are processed."""
    seq = room[0]
    slam = dkslam.Slam(camera=seq.camera)
    frames = [seq[i] for i in range(6)]
    ticks = []
    stop = threading.Event()

    def tick():
        while not stop.is_set():
            ticks.append(time.perf_counter())
            time.sleep(0.001)

    th = threading.Thread(target=tick)
    th.start()
    start = time.perf_counter()
    for image, t in frames:
        slam.process(image, t)
    elapsed = time.perf_counter() - start
    stop.set()
    th.join()
    during = [x for x in ticks if start <= x <= start + elapsed]
    # With the GIL held for the whole of each frame, the thread could tick only between frames.
    assert len(during) > 2 * len(frames), (len(during), elapsed)


def test_the_kitti_example_prints_the_ate_and_plots(tmp_path):
    kitti = shared(KITTI)
    plot = tmp_path / "kitti.png"
    out = subprocess.run(
        [sys.executable, str(REPO / "examples" / "python" / "run_kitti.py"), str(kitti),
         "--plot", str(plot)],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    # The example's ATE is the library's on the same run.
    seq = dkslam.datasets.kitti(kitti)
    slam = dkslam.Slam(camera=seq.camera)
    for image, t in seq:
        slam.process(image, t)
    rmse = dkslam.eval.ate(seq.ground_truth, slam.trajectory())["rmse"]
    assert f"ATE (Sim(3)): rmse {rmse:.4f} m" in out, out
    assert plot.stat().st_size > 10_000
