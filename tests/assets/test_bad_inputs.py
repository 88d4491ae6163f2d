"""Issue 21: every bad input refused by name, corrupted products caught, killed runs recovered.

Each case asserts the exact behaviour: the exit code or the error type, the file named in the
message, and that no product was written or changed (sha256 of every file under the storage
root before and after). The MOT inputs (``eh eval mot``, ``eh track mot``'s parsing) are tested
by their own module. Property-based tests (hypothesis) throw random and mutated inputs at the
capture parsers: nothing but CaptureFormatError may come out.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import cv2
import dagster as dg
import numpy as np
import pytest
from capture_factory import write_capture
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from eh_assets.defs.assets.manifest import CHECK_IMAGES, clip_manifest
from eh_assets.cli import app
from eh_assets.definitions import build_resources
from eh_assets.defs.assets._clip_asset import PRODUCT_IO_MANAGER_KEY
from eh_assets.defs.io_manager import SCRATCH_FOLDER, DamagedProductError, ProductIOManager, read_product, write_product
from eh_assets.defs.partitions import CLIPS, clips_partitions
from eh_assets.defs.resources import StorageResource
from eh_assets.run_health import HOST_TAG, fail_dead_runs, host_tags, process_alive_since
from eh_assets.defs.schedules import _clips_with_active_runs, busy_timeout_s
from eh_core.calibration.settings import SFM_SCRATCH_PREFIX
from eh_core.camera_poses import CameraPoses
from eh_core.capture import CaptureFormatError, discover_captures, read_aria_calib, read_colmap_text, read_manifest
from eh_core.capture.images import check_image
from eh_core.capture.layout import _read_metadata
from eh_core.scratch import remove_stale, scratch_dir

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DATA_SAMPLES = PROJECT_ROOT / "data_samples"
runner = CliRunner()


def tree_digest(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> hex); {} for a missing root."""
    if not root.exists():
        return {}
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def one_line(text: str) -> str:
    return " ".join(text.split())  # Typer wraps long messages


@pytest.fixture
def capture(tmp_path) -> Path:
    root = tmp_path / "data" / "clip_a"
    write_capture(root, exo_cameras=2, aria_devices=1, frames=4, with_mps=False, with_colmap=False)
    return root


# =========================================================================== frame images
def _image(capture: Path, view: str, frame: int) -> Path:
    return capture / view / f"{frame:05d}.jpg"


CAM02 = "exo/cam02/images"


@pytest.mark.parametrize(("damage", "problem"), [
    (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "truncated JPEG: no end-of-image marker"),
    (lambda p: p.write_bytes(b""), "empty image file (0 bytes)"),
    (lambda p: cv2.imwrite(str(p), np.zeros((30, 40, 3), np.uint8)), "image is 40x30, the other images of this view are 64x48"),
    (lambda p: p.write_bytes(b"GIF89a" + bytes(100)), "not a JPEG or PNG image"),
])
def test_a_bad_image_after_the_first_frame_is_named_and_its_frame_dropped(capture, damage, problem):
    bad = _image(capture, CAM02, 3)
    damage(bad)
    manifest = read_manifest(capture)
    assert manifest.frames == [1, 2, 4]  # frame 3 left out of every view
    assert manifest.timestamps_s == [0.0, 0.05, 0.15]  # the other frames keep their times
    assert list(manifest.bad_images) == [f"{CAM02}/00003.jpg"]
    assert manifest.bad_images[f"{CAM02}/00003.jpg"].startswith(problem)
    with pytest.raises(CaptureFormatError) as info:
        read_manifest(capture, on_bad_image="fail")
    assert info.value.path == bad and info.value.problem.startswith(problem)


def test_a_view_without_one_good_image_is_fatal(capture):
    for frame in range(1, 5):
        _image(capture, CAM02, frame).write_bytes(b"")
    with pytest.raises(CaptureFormatError) as info:
        read_manifest(capture)
    assert info.value.path == capture / CAM02 and "no readable image in this view" in info.value.problem


def test_check_image_reads_jpeg_and_png_and_refuses_a_cut_png(tmp_path):
    image = np.random.default_rng(0).integers(0, 255, (21, 34, 3), dtype=np.uint8)
    for suffix in (".jpg", ".png"):
        path = tmp_path / f"a{suffix}"
        cv2.imwrite(str(path), image)
        assert check_image(path) == (34, 21)
        assert check_image(path, (34, 21)) == (34, 21)
        with pytest.raises(CaptureFormatError, match="the other images of this view are 35x21"):
            check_image(path, (35, 21))
    cut = tmp_path / "cut.png"
    cut.write_bytes((tmp_path / "a.png").read_bytes()[:-12])
    with pytest.raises(CaptureFormatError, match="truncated PNG: no IEND chunk"):
        check_image(cut)


def test_clip_manifest_asset_names_each_bad_file_in_its_check(capture, tmp_path):
    _image(capture, CAM02, 2).write_bytes(b"")
    cut = _image(capture, "ego/aria01/images/rgb", 4)
    cut.write_bytes(cut.read_bytes()[:100])
    storage = tmp_path / "storage"
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, ["clip_a"])
        result = dg.materialize([clip_manifest], instance=instance, partition_key="clip_a",
                                resources=build_resources(data_root=capture.parent, storage_root=storage))
        assert result.success
        (check,) = result.get_asset_check_evaluations()
        assert check.check_name == CHECK_IMAGES and not check.passed
        assert check.severity == dg.AssetCheckSeverity.WARN
        files = check.metadata["files"].value
        assert sorted(files) == ["ego/aria01/images/rgb/00004.jpg", f"{CAM02}/00002.jpg"]
        assert check.metadata["frames_dropped"].value == 2
        assert f"{CAM02}/00002.jpg: empty image file (0 bytes)" in check.description
        stored = read_product(storage / "clip_manifest" / "clip_a.parquet")
        assert stored.frames == [1, 3] and stored.bad_images == files
        failing = dg.materialize([clip_manifest], instance=instance, partition_key="clip_a", raise_on_error=False,
                                 resources=build_resources(data_root=capture.parent, storage_root=storage),
                                 run_config={"ops": {"clip_manifest": {"config": {"on_bad_image": "fail"}}}})
        assert not failing.success
        (failure,) = failing.get_step_failure_events()
        assert (f"{cut}: truncated JPEG: no start-of-frame header found; also 1 bad image(s): "
                f"{CAM02}/00002.jpg: empty image file (0 bytes)") in str(failure.step_failure_data.error)


# =========================================================================== corrupted products
def _poses(n: int = 6) -> CameraPoses:
    rng = np.random.default_rng(4)
    T = np.tile(np.eye(4), (n, 1, 1))
    from scipy.spatial.transform import Rotation

    T[:, :3, :3] = Rotation.random(n, random_state=1).as_matrix()
    T[:, :3, 3] = rng.normal(size=(n, 3))
    params = np.full((n, 16), np.nan)
    params[:, :4] = [300.0, 300.0, 320.0, 180.0]
    return CameraPoses(view=np.array([f"cam{i + 1:02d}" for i in range(n)]), frame=np.full(n, -1),
                       model=np.array(["PINHOLE"] * n), width=np.full(n, 640), height=np.full(n, 360),
                       params=params, T_world_cam=T, ground_normal=[0.0, 0.0, 1.0], ground_offset=0.0,
                       source="sfm", devices={}, exo_reprojection_error_px=0.5)


def _write(product, path: Path, clip: str = "clip_a", asset: str = "camera_poses") -> Path:
    write_product(product, path, {b"eh.asset_key": asset.encode(), b"eh.partition": clip.encode()})
    return path


def _same(a: CameraPoses, b: CameraPoses) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=getattr(a, f).dtype.kind == "f")
               if isinstance(getattr(a, f), np.ndarray) else getattr(a, f) == getattr(b, f)
               for f in (x.name for x in dataclasses.fields(a)))


def test_no_single_bit_flip_is_read_as_different_values(tmp_path):
    """Flip one bit of every third byte in turn: each damaged file is refused, or reads back the very
    same product (the flip hit bytes that hold no values: statistics, padding)."""
    path = _write(_poses(), tmp_path / "camera_poses" / "clip_a.parquet")
    original, data = read_product(path), path.read_bytes()
    refused = same = 0
    for offset in range(4, len(data) - 4, 3):  # not the PAR1 magic at either end; a third of the bytes
        damaged = bytearray(data)
        damaged[offset] ^= 1 << (offset % 8)
        path.write_bytes(bytes(damaged))
        try:
            back = read_product(path)
        except DamagedProductError as exc:
            assert str(exc).startswith(f"{path}: ") and "eh annotate --clip clip_a --asset camera_poses" in str(exc)
            refused += 1
            continue
        assert _same(back, original), f"byte {offset}: read back different values without an error"
        same += 1
    assert refused > 0 and same > 0  # ~2/3 refused, ~1/3 harmless (page statistics, the footer's copies)


def test_a_flip_inside_a_column_is_refused_with_the_rebuild_command(tmp_path):
    import pyarrow.parquet as pq

    path = _write(_poses(40), tmp_path / "camera_poses" / "clip_a.parquet")
    column = pq.ParquetFile(path).metadata.row_group(0).column(6)  # T_world_cam's values
    start = column.dictionary_page_offset or column.data_page_offset
    damaged = bytearray(path.read_bytes())
    damaged[start + column.total_compressed_size // 2] ^= 0x04
    path.write_bytes(bytes(damaged))
    with pytest.raises(DamagedProductError) as info:
        read_product(path, CameraPoses)
    assert str(info.value).startswith(f"{path}: ")
    assert "`eh annotate --clip clip_a --asset camera_poses`" in str(info.value)


@pytest.mark.parametrize(("edit", "problem"), [
    (lambda T: T.__setitem__((2, 0, 3), np.inf), "column 'T_world_cam': 1 non-finite value(s), first in row 2"),
    (lambda T: T.__setitem__((3, 1, 1), np.nan), "column 'T_world_cam': 1 non-finite value(s), first in row 3"),
    (lambda T: T.__setitem__((1, slice(0, 3), 0), T[1, :3, 0] * 2), "1 row(s) not a rigid transform, first row 1"),
])
def test_impossible_values_with_good_checksums_are_refused(tmp_path, edit, problem):
    poses = _poses()
    T = poses.T_world_cam.copy()
    edit(T)
    path = _write(dataclasses.replace(poses, T_world_cam=T), tmp_path / "camera_poses" / "clip_a.parquet")
    with pytest.raises(DamagedProductError) as info:
        read_product(path)
    assert str(info.value).startswith(f"{path}: ") and problem in str(info.value)
    assert "eh annotate --clip clip_a --asset camera_poses" in str(info.value)


def test_a_downstream_asset_refuses_a_damaged_input_and_writes_nothing(tmp_path):
    storage = tmp_path / "storage"
    poses = _poses()
    T = poses.T_world_cam.copy()
    T[0, 2, 3] = np.nan
    bad = _write(dataclasses.replace(poses, T_world_cam=T), storage / "camera_poses" / "clip_a.parquet")
    source = dg.AssetSpec("camera_poses", partitions_def=clips_partitions).with_io_manager_key(PRODUCT_IO_MANAGER_KEY)

    @dg.asset(partitions_def=clips_partitions, io_manager_key=PRODUCT_IO_MANAGER_KEY)
    def follower(camera_poses: CameraPoses) -> CameraPoses:
        return camera_poses

    before = tree_digest(storage)
    with dg.instance_for_test() as instance:
        instance.add_dynamic_partitions(CLIPS, ["clip_a"])
        result = dg.materialize([source, follower], instance=instance, partition_key="clip_a", raise_on_error=False,
                                resources={PRODUCT_IO_MANAGER_KEY: ProductIOManager(storage=StorageResource(root=str(storage)))})
    assert not result.success
    message = str(result.get_step_failure_events()[0].step_failure_data.error)
    assert f"{bad}: column 'T_world_cam': 1 non-finite value(s), first in row 0" in message
    assert tree_digest(storage) == before and not (storage / "follower").exists()


# --------------------------------------------------------------------------- eh export mesh
@pytest.fixture(scope="module")
def mesh_storage(tmp_path_factory) -> Path:
    from eh_core.body.anny_model import AnnyBody
    from eh_core.meshes import meshes_from_ground_truth

    root = tmp_path_factory.mktemp("mesh_storage")
    truth = meshes_from_ground_truth(DATA_SAMPLES / "tagging_s01", AnnyBody(device="cpu"))
    write_product(truth, root / "meshes" / "tagging_s01.parquet",
                  {b"eh.asset_key": b"meshes", b"eh.partition": b"tagging_s01"})
    return root


def _export(storage: Path, out, person: int = 1, frame: int = 30):
    return runner.invoke(app, ["export", "mesh", "tagging_s01", str(out), "--person", str(person),
                               "--frame", str(frame), "--storage-root", str(storage)])


def test_export_mesh_refuses_non_finite_vertices_and_writes_nothing(mesh_storage, tmp_path):
    storage = tmp_path / "storage"
    meshes = read_product(mesh_storage / "meshes" / "tagging_s01.parquet")
    orient = meshes.global_orient.copy()
    orient[(meshes.person == 1) & (meshes.frame == 30)] = 1e200  # finite, but its rotation is not: NaN vertices
    _write(dataclasses.replace(meshes, global_orient=orient), storage / "meshes" / "tagging_s01.parquet",
           "tagging_s01", "meshes")
    before = tree_digest(storage)
    out = tmp_path / "out" / "m.glb"
    result = _export(storage, out)
    assert result.exit_code == 2, result.output
    assert "vertices are not finite" in one_line(result.output)
    assert f"{storage / 'meshes' / 'tagging_s01.parquet'}" in one_line(result.output)
    assert not out.exists() and not out.parent.exists() and tree_digest(storage) == before


def test_export_mesh_refuses_a_damaged_product_naming_it(mesh_storage, tmp_path):
    storage = tmp_path / "storage"
    path = storage / "meshes" / "tagging_s01.parquet"
    path.parent.mkdir(parents=True)
    data = bytearray((mesh_storage / "meshes" / "tagging_s01.parquet").read_bytes())
    data[len(data) // 3] ^= 0x20
    path.write_bytes(bytes(data))
    out = tmp_path / "m.ply"
    result = _export(storage, out)
    assert result.exit_code == 2, result.output
    text = one_line(result.output)
    assert f"error: {path}: " in text and "eh annotate --clip tagging_s01 --asset meshes" in text
    assert not out.exists()


@pytest.mark.parametrize("where", ["proc", "under_a_file", "a_folder"])
def test_export_mesh_to_an_unwritable_path_exits_2(mesh_storage, tmp_path, where):
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "folder.glb").mkdir()
    out = {"proc": Path("/proc/eh-test/m.glb"), "under_a_file": tmp_path / "file.txt" / "m.glb",
           "a_folder": tmp_path / "folder.glb"}[where]
    before = tree_digest(tmp_path)
    result = _export(mesh_storage, out)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and f"error: {out}: " in one_line(result.output)
    assert tree_digest(tmp_path) == before and list((tmp_path / "folder.glb").iterdir()) == []


# =========================================================================== discovery
def test_discovery_does_not_follow_links_out_of_the_root_nor_loop(tmp_path):
    root = tmp_path / "root"
    write_capture(root / "a" / "clip_a", frames=2, with_mps=False, with_colmap=False)
    write_capture(tmp_path / "outside" / "clip_x", frames=2, with_mps=False, with_colmap=False)
    (root / "up").symlink_to("..")  # the case of issue 21: would reach every capture of tmp_path
    (root / "out").symlink_to(tmp_path / "outside")
    (root / "slash").symlink_to("/")
    (root / "a" / "loop").symlink_to("..")
    (root / "b").mkdir()
    (root / "b" / "alias").symlink_to(root / "a" / "clip_a")  # inside: the same capture, once
    (root / "linked").symlink_to(root / "a")  # a linked folder inside the root holding a capture
    assert discover_captures(root) == {"a-clip_a": root / "a" / "clip_a"}
    (root / "x").symlink_to(tmp_path / "outside" / "clip_x")  # a capture linked in on purpose: registered
    assert discover_captures(root) == {"a-clip_a": root / "a" / "clip_a", "x": root / "x"}


def test_annotate_registers_only_the_captures_inside_the_root(tmp_path, monkeypatch):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    monkeypatch.setenv("EH_STORAGE_ROOT", str(tmp_path / "storage"))
    root = tmp_path / "root"
    write_capture(root / "clip_a", frames=2, with_mps=False, with_colmap=False)
    write_capture(tmp_path / "clip_x", frames=2, with_mps=False, with_colmap=False)
    (root / "up").symlink_to("..")
    result = runner.invoke(app, ["annotate", str(root), "--asset", "clip_manifest"])
    assert result.exit_code == 0, result.output
    with dg.DagsterInstance.from_config(str(tmp_path / "home")) as instance:
        assert instance.get_dynamic_partitions(CLIPS) == ["clip_a"]
    assert sorted(p.name for p in (tmp_path / "storage" / "clip_manifest").iterdir()) == ["clip_a.parquet"]


def test_the_folder_sensor_requests_only_the_captures_inside_the_root(tmp_path):
    from eh_assets.defs.resources import DataRootResource
    from eh_assets.defs.sensors import clip_folder_sensor

    root = tmp_path / "root"
    (root / "clip_a" / "exo" / "cam01" / "images").mkdir(parents=True)
    (tmp_path / "clip_x" / "exo" / "cam01" / "images").mkdir(parents=True)
    (root / "up").symlink_to("..")
    (root / "clip_a" / "exo" / "cam01" / "loop").symlink_to("../..")
    with dg.instance_for_test() as instance:
        context = dg.build_sensor_context(instance=instance, resources={"data_root": DataRootResource(path=str(root))})
        result = clip_folder_sensor(context)
    assert [r.partition_key for r in result.run_requests] == ["clip_a"]


# =========================================================================== CLI
def test_non_utf8_metadata_json_is_named(capture, tmp_path):
    path = capture / "metadata.json"
    path.write_bytes(b'{"scene": "caf\xe9"}')
    with pytest.raises(CaptureFormatError) as info:
        read_manifest(capture)
    assert info.value.path == path and info.value.problem == "not UTF-8 text: byte 0xe9 at offset 14"
    out = tmp_path / "m.ply"
    result = runner.invoke(app, ["export", "mesh", str(capture), str(out), "--person", "0", "--frame", "1",
                                 "--storage-root", str(tmp_path / "storage")])
    assert result.exit_code == 2 and f"error: {path}: not UTF-8 text" in one_line(result.output)
    assert not out.exists() and not (tmp_path / "storage").exists()


def test_annotate_names_a_non_utf8_metadata_json_and_writes_no_product(capture, tmp_path, monkeypatch):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path / "home"))
    path = capture / "metadata.json"
    path.write_bytes(b'{"scene": "caf\xe9"}')
    result = runner.invoke(app, ["annotate", str(capture.parent), "--asset", "clip_manifest",
                                 "--storage-root", str(tmp_path / "storage")])
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert f"error: clip_manifest [clip_a]: CaptureFormatError: {path}: not UTF-8 text: byte 0xe9 at offset 14" \
        in one_line(result.output)
    assert tree_digest(tmp_path / "storage") == {}


def _detections(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{f},-1,{10 + f},20,30,60,0.9,-1,-1,-1\n" for f in range(1, 6)))
    return path


@pytest.mark.parametrize("where", ["proc", "under_a_file", "a_folder"])
def test_track_mot_to_an_unwritable_out_exits_2(tmp_path, where):
    det = _detections(tmp_path / "det" / "det.txt")
    (tmp_path / "file.txt").write_text("x")
    (tmp_path / "folder").mkdir()
    out = {"proc": Path("/proc/eh-test/t.txt"), "under_a_file": tmp_path / "file.txt" / "t.txt",
           "a_folder": tmp_path / "folder"}[where]
    before = tree_digest(tmp_path)
    result = runner.invoke(app, ["track", "mot", "--detections", str(det), "--tracker", "sort", "--out", str(out)])
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output and f"error: {out}: cannot write here" in one_line(result.output)
    assert tree_digest(tmp_path) == before


def test_paths_typed_on_the_command_line_resolve_against_the_current_directory(tmp_path, monkeypatch):
    work = tmp_path / "elsewhere"
    _detections(work / "det.txt")
    monkeypatch.chdir(work)
    before = tree_digest(PROJECT_ROOT / "out")
    result = runner.invoke(app, ["track", "mot", "--detections", "det.txt", "--tracker", "sort", "--out", "out/t.txt"])
    assert result.exit_code == 0, result.output
    assert (work / "out" / "t.txt").is_file() and str(work / "out" / "t.txt") in result.output
    assert tree_digest(PROJECT_ROOT / "out") == before  # nothing written into the checkout
    help_text = one_line(runner.invoke(app, ["--help"]).output)
    assert "Paths typed on the command line are relative to the current directory" in help_text


# =========================================================================== killed runs
def _status(home: Path) -> list[tuple[str, dg.DagsterRunStatus]]:
    with dg.DagsterInstance.from_config(str(home)) as instance:
        return [(r.dagster_run.run_id, r.dagster_run.status) for r in instance.get_run_records()]


def test_a_killed_annotate_run_is_failed_at_the_next_start_and_its_scratch_removed(tmp_path):
    """A real `eh annotate` (camera_poses by SfM on the sample clip) SIGKILLed while SfM works
    (fencing_s02: tagging_s01 is in the release layout, whose COLMAP model needs no SfM)."""
    home, storage = tmp_path / "home", tmp_path / "storage"
    env = {**os.environ, "DAGSTER_HOME": str(home), "EH_STORAGE_ROOT": str(storage), "PYTHONPATH": str(PROJECT_ROOT)}
    command = [sys.executable, "-m", "eh_assets.cli", "annotate", str(DATA_SAMPLES), "--clip", "fencing_s02",
               "--asset", "camera_poses"]
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    scratch = storage / SCRATCH_FOLDER
    try:
        deadline = time.monotonic() + 240
        while not list(scratch.glob(f"{SFM_SCRATCH_PREFIX}{proc.pid}-*")):
            assert proc.poll() is None and time.monotonic() < deadline, "SfM never started"
            time.sleep(0.2)
        time.sleep(1.0)  # inside SfM: feature extraction writes its database
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    (left,) = scratch.iterdir()  # SIGKILL: no cleanup ran
    assert left.name.startswith(f"{SFM_SCRATCH_PREFIX}{proc.pid}-")
    ((run_id, status),) = _status(home)
    assert status == dg.DagsterRunStatus.STARTED  # what Dagster alone would show forever
    with dg.DagsterInstance.from_config(str(home)) as instance:
        assert _clips_with_active_runs(instance, ["fencing_s02"]) == {"fencing_s02"}  # busy, so far
        assert instance.get_run_by_id(run_id).tags[HOST_TAG] == host_tags()[HOST_TAG]
    before = tree_digest(storage / "clip_manifest")
    result = subprocess.run([sys.executable, "-m", "eh_assets.cli", "annotate", str(DATA_SAMPLES), "--clip",
                             "fencing_s02", "--asset", "clip_manifest"], env=env, capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    assert f"note: run {run_id} was left STARTED by a process that is gone; marked failed" in result.stdout
    assert f"note: removed {left}" in result.stdout and list(scratch.iterdir()) == []
    statuses = dict(_status(home))
    assert statuses[run_id] == dg.DagsterRunStatus.FAILURE
    with dg.DagsterInstance.from_config(str(home)) as instance:
        assert _clips_with_active_runs(instance, ["fencing_s02"]) == set()  # the schedule takes it again
        (failure,) = instance.all_logs(run_id, of_type=dg.DagsterEventType.RUN_FAILURE)
        assert f"process {proc.pid} on {host_tags()[HOST_TAG]} is gone (killed?)" in failure.dagster_event.message
    assert set(tree_digest(storage / "clip_manifest")) == set(before) | {"fencing_s02.parquet"}


def test_only_runs_whose_process_is_gone_are_failed_and_an_old_busy_run_times_out():
    from dagster._core.events import EngineEventData
    from dagster._core.test_utils import create_run_for_test

    assert process_alive_since(os.getpid(), time.time())
    assert not process_alive_since(os.getpid(), time.time() - 3600 * 24 * 365 * 30)  # a reused pid: started later
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    started = dg.DagsterRunStatus.STARTED
    with dg.instance_for_test() as instance:
        tags = {**host_tags(), "dagster/partition": "c"}
        live = create_run_for_test(instance, job_name="j", status=started, tags=tags)
        dead = create_run_for_test(instance, job_name="j", status=started, tags=tags)
        launching = create_run_for_test(instance, job_name="j", status=started, tags=tags)
        other_host = create_run_for_test(instance, job_name="j", status=started, tags={HOST_TAG: "elsewhere"})
        for run, pid in ((live, os.getpid()), (dead, gone.pid), (other_host, gone.pid)):
            instance.report_engine_event(f"Executing steps in process (pid: {pid})", run,
                                         EngineEventData.in_process(pid))
        assert fail_dead_runs(instance) == [dead.run_id]
        status = {r.run_id: instance.get_run_by_id(r.run_id).status for r in (live, dead, launching, other_host)}
        assert status == {live.run_id: started, dead.run_id: dg.DagsterRunStatus.FAILURE,
                          launching.run_id: started, other_host.run_id: started}
        assert _clips_with_active_runs(instance, ["c"], timeout_s=60) == {"c"}
        assert _clips_with_active_runs(instance, ["c"], timeout_s=60, now=time.time() + 61) == set()
    assert busy_timeout_s("90") == 90.0 and busy_timeout_s("") == 24 * 3600.0
    with pytest.raises(ValueError, match="EH_BUSY_TIMEOUT_S"):
        busy_timeout_s("soon")


def test_scratch_is_removed_on_every_exit_path_and_a_dead_process_s_at_the_next_start(tmp_path):
    with pytest.raises(RuntimeError):
        with scratch_dir(tmp_path, "eh-t-") as folder:
            (folder / "db").write_bytes(b"x" * 100)
            raise RuntimeError("boom")
    assert not folder.exists()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / f"eh-t-{dead.pid}-abc").mkdir()
    (tmp_path / f"eh-t-{os.getpid()}-live").mkdir()  # a live process's: kept
    with scratch_dir(tmp_path, "eh-t-") as folder:
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted([f"eh-t-{os.getpid()}-live", folder.name])
    assert remove_stale(tmp_path, "eh-t-") == []


# =========================================================================== parsers, property-based
PARSER_SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _mutations():
    """A valid file's bytes -> mutated bytes: flips, cuts, insertions, duplicated lines."""
    return st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert", "delete", "swapline"]),
                              st.integers(0, 10**6), st.binary(min_size=1, max_size=8)), min_size=1, max_size=4)


def _mutate(data: bytes, ops) -> bytes:
    out = bytearray(data)
    for op, at, payload in ops:
        i = at % (len(out) + 1)
        if op == "flip" and out:
            out[i % len(out)] ^= payload[0] or 1
        elif op == "cut":
            del out[i:]
        elif op == "insert":
            out[i:i] = payload
        elif op == "delete":
            del out[i:i + len(payload)]
        elif op == "swapline":
            lines = bytes(out).split(b"\n")
            if len(lines) > 1:
                j = i % len(lines)
                lines[j], lines[-1 - j] = lines[-1 - j], lines[j]
                out = bytearray(b"\n".join(lines))
    return bytes(out)


def _only_capture_errors(parse, path: Path) -> None:
    try:
        parse(path)
    except CaptureFormatError as exc:
        assert exc.path.name == path.name or path.parent in exc.path.parents or exc.path == path.parent
    # anything else propagates and fails the test with its traceback


@pytest.fixture(scope="module")
def valid_capture(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("valid") / "clip"
    write_capture(root, exo_cameras=2, aria_devices=1, frames=2, with_mps=False, with_colmap=True)
    return root


@PARSER_SETTINGS
@given(data=st.binary(max_size=600) | st.text(max_size=300).map(str.encode), ops=_mutations())
def test_calib_text_parser_raises_only_capture_errors(valid_capture, tmp_path_factory, data, ops):
    path = tmp_path_factory.mktemp("calib") / "00001.txt"
    good = (valid_capture / "ego" / "aria01" / "calib" / "00001.txt").read_bytes()
    for content in (data, _mutate(good, ops)):
        path.write_bytes(content)
        _only_capture_errors(read_aria_calib, path)


@PARSER_SETTINGS
@given(which=st.sampled_from(["cameras.txt", "images.txt", "points3D.txt"]), data=st.binary(max_size=400),
       ops=_mutations())
def test_colmap_text_parser_raises_only_capture_errors(valid_capture, tmp_path_factory, which, data, ops):
    folder = tmp_path_factory.mktemp("colmap")
    for name in ("cameras.txt", "images.txt", "points3D.txt"):
        (folder / name).write_bytes((valid_capture / "colmap" / "workplace" / name).read_bytes())
    good = (folder / which).read_bytes()
    for content in (data, _mutate(good, ops)):
        (folder / which).write_bytes(content)
        _only_capture_errors(read_colmap_text, folder)


_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                     lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
                     max_leaves=12)
_META_KEYS = ["format", "version", "clip", "scene", "split", "fps", "wearers", "simulated"]


@PARSER_SETTINGS
@given(data=st.binary(max_size=300), meta=st.dictionaries(st.sampled_from(_META_KEYS), _JSON, max_size=8),
       ops=_mutations())
def test_metadata_json_parser_raises_only_capture_errors(valid_capture, tmp_path_factory, data, meta, ops):
    folder = tmp_path_factory.mktemp("meta")
    path = folder / "metadata.json"
    good = (valid_capture / "metadata.json").read_bytes()
    for content in (data, json.dumps(meta).encode(), _mutate(good, ops)):
        path.write_bytes(content)
        _only_capture_errors(_read_metadata, folder)
