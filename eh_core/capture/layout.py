"""Finding captures under a data root and reading one into a ClipManifest.

The layout is documented in ``docs/capture-format.md``; every rule enforced here is listed
there under "What the reader checks".
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import unicodedata
from pathlib import Path

import numpy as np

from eh_core.capture.aria_calib import STREAMS, list_calib_files, read_aria_calib
from eh_core.capture.errors import CaptureFormatError
from eh_core.capture.images import check_image, list_frame_images
from eh_core.capture.manifest import ClipManifest
from eh_core.capture.mps import check_trajectory_header
from eh_core.capture.sequence_config import (
    SequenceConfig,
    check_against_capture,
    find_sequence_config,
    read_sequence_config,
)

log = logging.getLogger(__name__)
EXO_CAMERA = re.compile(r"^cam\d{2,}$")
EGO_DEVICE = re.compile(r"^aria(\d{2,})$")
METADATA_FILE = "metadata.json"
METADATA_FORMAT = "egohumans-capture"
METADATA_VERSION = 1
DEFAULT_FPS = 20.0  # EgoHumans release frame rate
SPLITS = ("train", "test")
COLMAP_DIR = Path("colmap") / "workplace"
COLMAP_FILES = ("cameras.txt", "images.txt", "points3D.txt")
MPS_TRAJECTORY = Path("mps") / "closed_loop_trajectory.csv"
BAD_IMAGE_POLICIES = ("drop", "fail")
ARIA_ORIENTATIONS = ("sensor", "upright")  # eh_core.cameras.orientation.ORIENTATIONS


def slugify(text: str) -> str:
    """Partition key for ``text``: lower case ``[a-z0-9_-]``, other runs -> ``-``, ends stripped.

    Accents are folded first (``"Café"`` -> ``"cafe"``). Raises ValueError when nothing usable
    is left, since Dagster partition keys cannot be empty.
    """
    folded = unicodedata.normalize("NFKD", text).encode("ascii", "ignore").decode("ascii")
    slug = re.sub(r"[^a-z0-9_-]+", "-", folded.lower()).strip("-")
    if not slug:
        raise ValueError(f"{text!r} has no characters usable in a partition key")
    return slug


def is_capture_dir(path: Path) -> bool:
    """Whether ``path`` is a capture folder: it holds ``ego/`` and/or ``exo/``."""
    path = Path(path)
    return (path / "ego").is_dir() or (path / "exo").is_dir()


def discover_captures(data_root: Path) -> dict[str, Path]:
    """Every capture folder under ``data_root``, keyed by the slug of its relative path.

    Searched recursively (the release nests ``01_tagging/001_tagging``), hidden folders
    skipped, never inside a capture. The key joins the path parts with ``-``
    (``01_tagging/001_tagging`` -> ``01_tagging-001_tagging``); a root that is itself a
    capture is keyed by its own name. Raises CaptureFormatError when the root is missing,
    holds no capture, or two captures have the same key.

    Symbolic links: a link to a capture folder is registered wherever the capture lives (a
    capture linked into the root on purpose); any other linked folder is walked only when its
    target lies inside the data root (``up -> ..`` or a link to ``/`` is never searched, so no
    capture outside the root is found through it); each real folder is walked once (no loops);
    a capture reached both directly and through a link is registered once, under its direct
    path.
    """
    root = Path(data_root)
    if not root.is_dir():
        raise CaptureFormatError(root, "data root not found")
    root_real = os.path.realpath(root)
    found: dict[str, Path] = {}
    reals: set[str] = set()  # real folders of the captures found

    def inside(real: str) -> bool:
        return real == root_real or real.startswith(root_real.rstrip(os.sep) + os.sep)

    def add(folder: Path, real: str) -> None:
        if real in reals:
            return  # the same capture again, through a link
        relative = folder.relative_to(root)
        key = slugify("-".join(relative.parts) if relative.parts else root.resolve().name)
        if key in found:
            raise CaptureFormatError(
                folder, f"capture key {key!r} is also the key of {found[key]}; rename one of them"
            )
        found[key] = folder
        reals.add(real)

    # Two walks: real folders first, so a capture also linked from elsewhere keeps its own
    # path as key; then the links that stay inside the root, each real folder once.
    for follow in (False, True):
        visited: set[str] = set()
        for current, dirs, _files in os.walk(root, followlinks=follow):
            real = os.path.realpath(current)
            folder = Path(current)
            if not inside(real) and not is_capture_dir(folder):  # a link out of the data root
                dirs[:] = []
                continue
            if is_capture_dir(folder):
                add(folder, real)
                dirs[:] = []  # do not descend into a capture
                continue
            if real in visited:  # a symlink loop, or a folder reached twice
                dirs[:] = []
                continue
            visited.add(real)
            dirs[:] = sorted(d for d in dirs if not d.startswith(".") and (
                inside(os.path.realpath(os.path.join(current, d))) or is_capture_dir(folder / d)))
    if not found:
        raise CaptureFormatError(root, "no capture folders found (a capture holds ego/ and/or exo/)")
    return dict(sorted(found.items()))


# --------------------------------------------------------------------------- metadata.json
def _read_metadata(capture: Path) -> dict:
    path = capture / METADATA_FILE
    if not path.exists():
        return {}
    try:
        meta = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise CaptureFormatError(path, f"not UTF-8 text: byte 0x{exc.object[exc.start]:02x} at offset {exc.start}") from None
    except json.JSONDecodeError as exc:
        raise CaptureFormatError(path, f"invalid JSON: {exc.msg}", exc.lineno) from None
    except RecursionError:
        raise CaptureFormatError(path, "invalid JSON: nested too deeply") from None
    except OSError as exc:
        raise CaptureFormatError(path, f"cannot read: {exc.strerror}") from None
    if not isinstance(meta, dict):
        raise CaptureFormatError(path, "must hold a JSON object")

    def fail(problem: str) -> None:
        raise CaptureFormatError(path, problem)

    if "format" in meta and meta["format"] != METADATA_FORMAT:
        fail(f"format is {meta['format']!r}, expected {METADATA_FORMAT!r}")
    if "version" in meta and meta["version"] != METADATA_VERSION:
        fail(f"version {meta['version']!r} is not supported (this reader knows version {METADATA_VERSION})")
    for key in ("clip", "scene"):
        if key in meta and not isinstance(meta[key], str):
            fail(f"{key} must be a string")
    if "split" in meta and meta["split"] not in SPLITS:
        fail(f"split is {meta['split']!r}, expected one of {SPLITS}")
    if "fps" in meta:
        fps = meta["fps"]
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
            fail(f"fps must be a positive number, got {fps!r}")
    if "wearers" in meta:
        wearers = meta["wearers"]
        if not isinstance(wearers, dict) or not all(
            isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in wearers.values()
        ):
            fail('wearers must map devices to person ids >= 0, e.g. {"aria01": 0}')
        if len(set(wearers.values())) != len(wearers):
            fail(f"wearers gives one person id to two devices: {wearers}")
    if "aria_orientation" in meta and meta["aria_orientation"] not in ARIA_ORIENTATIONS:
        fail(f"aria_orientation is {meta['aria_orientation']!r}, expected one of {ARIA_ORIENTATIONS}")
    if "simulated" in meta and not (
        isinstance(meta["simulated"], list) and all(isinstance(s, str) for s in meta["simulated"])
    ):
        fail("simulated must be a list of strings")
    return meta


def _default_scene(capture: Path) -> str:
    # Release folders are NNN_scene (e.g. 001_tagging): the scene is the name without the number.
    return re.sub(r"^\d+_", "", capture.name)


# --------------------------------------------------------------------------- views
def _sub_dirs(folder: Path, pattern: re.Pattern) -> list[Path]:
    return sorted(p for p in folder.iterdir() if p.is_dir() and pattern.match(p.name))


def _check_same_frames(views: list[tuple[str, Path, list[int]]]) -> list[int]:
    """All views must hold the same frames; the first view missing one names it."""
    union = sorted(set().union(*(set(frames) for _, _, frames in views)))
    for _view, image_dir, frames in views:
        missing = sorted(set(union) - set(frames))
        if missing:
            other = next(d for _, d, f in views if missing[0] in f)
            shown = ", ".join(f"{m:05d}.jpg" for m in missing[:5]) + (" ..." if len(missing) > 5 else "")
            raise CaptureFormatError(
                image_dir,
                f"{len(missing)} frame(s) missing that other views have: {shown} (e.g. in {other})",
            )
    return union


def _frame_of(relative_image: str) -> int:
    return int(Path(relative_image).stem)


def _calib_frames(ego: Path, devices: list[str]) -> list[int]:
    """The calib files' frames, the same for every device (official ``EgoExoScene`` asserts one
    ``total_time``); a device lacking a frame that another has names its calib folder."""
    per_device = {name: set(list_calib_files(ego / name / "calib")) for name in devices}
    union = set().union(*per_device.values())
    for name in devices:
        missing = sorted(union - per_device[name])
        if missing:
            other = next(d for d in devices if missing[0] in per_device[d])
            raise CaptureFormatError(
                ego / name / "calib",
                f"no calibration for {len(missing)} frame(s) that {other} has, first {missing[0]:05d}.txt",
            )
    if not union:
        raise CaptureFormatError(ego / devices[0] / "calib", "no calibration files (%05d.txt)")
    return sorted(union)


def _check_required_frames(views: list[tuple[str, Path, list[int]]], required: list[int], calib_dir: Path) -> list[int]:
    """Every view holds an image for every frame the calib files have; the first view lacking
    one is named with the frames (and a view that has the first of them)."""
    for _view, image_dir, frames in views:
        missing = sorted(set(required) - set(frames))
        if missing:
            other = next((d for _, d, f in views if missing[0] in f), None)
            shown = ", ".join(f"{m:05d}.jpg" for m in missing[:5]) + (" ..." if len(missing) > 5 else "")
            where = f"e.g. in {other}" if other is not None else "no view has it"
            raise CaptureFormatError(
                image_dir,
                f"{len(missing)} frame(s) missing that the calib files ({calib_dir}) have: {shown} ({where})",
            )
    return list(required)


def read_manifest(capture_dir: Path, clip: str | None = None, on_bad_image: str = "drop",
                  sequence_config: str | Path | None = None) -> ClipManifest:
    """Validate a capture folder and describe it as a ClipManifest (one row per view).

    ``clip`` is the partition key to record; default: ``metadata.json``'s ``clip`` or the
    folder name, slugified. Raises CaptureFormatError (file, line when known, problem) on
    the first violation of the rules in docs/capture-format.md. Checks every image cheaply
    (``images.check_image``: header, size against the view's usual size, end marker) and
    reads every calib file; never decodes images.

    ``on_bad_image``: ``"drop"`` — a frame with a bad image in any view is left out of
    ``frames`` (every view, so all stages see the same frames) and the file is listed in
    ``bad_images``; a view left without any good image is still fatal. ``"fail"`` — the first
    bad images raise CaptureFormatError naming each of them.

    ``sequence_config``: an official-style sequence YAML (``sequence_config.read_sequence_config``);
    default: the one in the capture folder, if any. Its ``INVALID_ARIAS`` / ``INVALID_EXOS`` are
    left out of the manifest (so out of every product); the rest is kept in ``sequence_config``.
    """
    if on_bad_image not in BAD_IMAGE_POLICIES:
        raise ValueError(f"on_bad_image must be one of {BAD_IMAGE_POLICIES}, got {on_bad_image!r}")
    capture = Path(capture_dir)
    if not capture.is_dir():
        raise CaptureFormatError(capture, "capture folder not found")
    if not is_capture_dir(capture):
        raise CaptureFormatError(capture, "not a capture: holds neither ego/ nor exo/")
    meta = _read_metadata(capture)
    # A metadata.json is ours: its clips store the sensor orientation unless it says otherwise;
    # without one the capture is a release sequence, whose Aria images are upright.
    orientation = meta.get("aria_orientation", "sensor" if (capture / METADATA_FILE).exists() else "upright")
    config_path = Path(sequence_config) if sequence_config is not None else find_sequence_config(capture)
    settings = read_sequence_config(config_path) if config_path is not None else SequenceConfig()
    rows: list[dict] = []
    frame_sets: list[tuple[str, Path, list[int]]] = []

    bad: dict[str, str] = {}  # image path (relative to the capture) -> problem
    bad_frames: set[int] = set()

    def add_view(view: str, device: str, kind: str, stream: str, image_dir: Path) -> None:
        images = list_frame_images(image_dir)
        width, height = _check_view_images(capture, image_dir, images, bad, bad_frames)
        rows.append(
            dict(view=view, device=device, kind=kind, stream=stream, width=width, height=height,
                 num_images=len(images), image_dir=image_dir.relative_to(capture).as_posix())
        )
        frame_sets.append((view, image_dir, list(images)))

    exo = capture / "exo"
    if exo.is_dir():
        cams = _sub_dirs(exo, EXO_CAMERA)
        if not cams:
            raise CaptureFormatError(exo, "holds no camera folders (camNN)")
        for cam in cams:
            if cam.name not in settings.invalid_exos:  # official EgoExoScene: INVALID_EXOS skipped
                add_view(cam.name, cam.name, "exo", "", cam / "images")

    ego = capture / "ego"
    devices: list[str] = []
    if ego.is_dir():
        arias = _sub_dirs(ego, EGO_DEVICE)
        if not arias:
            raise CaptureFormatError(ego, "holds no Aria device folders (ariaNN)")
        for aria in arias:
            if aria.name in settings.invalid_arias:  # official EgoExoScene: INVALID_ARIAS skipped
                continue
            devices.append(aria.name)
            for stream in STREAMS:
                add_view(f"{aria.name}/{stream}", aria.name, "ego", stream, aria / "images" / stream)

    check_against_capture(settings, [a.name for a in _sub_dirs(ego, EGO_DEVICE)] if ego.is_dir() else [],
                          [c.name for c in _sub_dirs(exo, EXO_CAMERA)] if exo.is_dir() else [], capture / COLMAP_DIR)
    if not rows:
        raise CaptureFormatError(Path(settings.path or capture), "every device and camera is excluded")

    # Frames: with Aria devices, 1..N of the calib files (official ``AriaHuman.total_time``);
    # every view needs those frames, extra images are ignored with a warning. Exo only: the
    # frames every view shares.
    extra_images: dict[str, int] = {}
    if devices:
        all_frames = _calib_frames(ego, devices)
        all_frames = _check_required_frames(frame_sets, all_frames, ego / devices[0] / "calib")
        for view, image_dir, view_frames in frame_sets:
            extra = sorted(set(view_frames) - set(all_frames))
            if extra:
                extra_images[view] = len(extra)
                log.warning("%s: %d image(s) for frames the calib files do not have (ignored), first %05d.jpg",
                            image_dir, len(extra), extra[0])
        used = set(all_frames)
        bad = {k: v for k, v in bad.items() if _frame_of(k) in used}
        bad_frames &= used
        for name in devices:
            for path in list_calib_files(ego / name / "calib").values():
                read_aria_calib(path)
    else:
        all_frames = _check_same_frames(frame_sets)
    if bad and on_bad_image == "fail":
        first = min(bad)
        rest = {k: v for k, v in bad.items() if k != first}
        raise CaptureFormatError(capture / first, bad[first] + (f"; also {_bad_images_text(rest)}" if rest else ""))
    frames = [f for f in all_frames if f not in bad_frames]
    if not frames:
        raise CaptureFormatError(capture, f"every frame has a bad image: {_bad_images_text(bad)}")

    has_mps = []
    for name in devices:
        trajectory = ego / name / MPS_TRAJECTORY
        if trajectory.is_file():
            check_trajectory_header(trajectory)
            has_mps.append(name)

    colmap = capture / COLMAP_DIR
    has_colmap = False
    if colmap.is_dir():
        present = [f for f in COLMAP_FILES if (colmap / f).is_file()]
        if present and len(present) < len(COLMAP_FILES):
            missing_files = sorted(set(COLMAP_FILES) - set(present))
            raise CaptureFormatError(colmap, f"incomplete COLMAP text model: {', '.join(missing_files)} missing")
        if not present and any(colmap.glob("*.bin")):
            raise CaptureFormatError(
                colmap, "binary COLMAP model; this reader needs the text model "
                "(colmap model_converter --output_type TXT)"
            )
        has_colmap = bool(present)

    gt = capture / "gt"
    has_gt = gt.is_dir() and any(p.is_file() for p in gt.rglob("*"))

    fps = float(meta.get("fps", DEFAULT_FPS))
    wearers = meta.get("wearers")
    if wearers is None:  # official EgoExoScene: person id = order among the valid Arias
        wearers = {d: i for i, d in enumerate(devices)}
    else:
        wearers = {d: p for d, p in wearers.items() if d not in settings.invalid_arias}
    if set(wearers) != set(devices):
        raise CaptureFormatError(
            capture / METADATA_FILE,
            f"wearers names devices {sorted(wearers)}, but ego/ holds {devices}",
        )
    if clip is None:
        clip = slugify(meta.get("clip") or capture.name)
    elif slugify(clip) != clip:
        raise ValueError(f"clip {clip!r} is not a partition key (slug would be {slugify(clip)!r})")

    def column(key: str, dtype) -> np.ndarray:
        return np.array([r[key] for r in rows], dtype=dtype)

    return ClipManifest(
        view=column("view", str),
        device=column("device", str),
        kind=column("kind", str),
        stream=column("stream", str),
        width=column("width", np.int64),
        height=column("height", np.int64),
        num_images=column("num_images", np.int64),
        image_dir=column("image_dir", str),
        clip=clip,
        root=str(capture.resolve()),
        scene=str(meta.get("scene", _default_scene(capture))),
        split=str(meta.get("split", "train")),
        fps=fps,
        frames=[int(f) for f in frames],
        timestamps_s=[(f - all_frames[0]) / fps for f in frames],  # a dropped first frame moves no time
        wearers={d: int(wearers[d]) for d in devices},
        has_colmap=has_colmap,
        has_mps=has_mps,
        has_gt=has_gt,
        simulated=list(meta.get("simulated", [])),
        bad_images=dict(sorted(bad.items())),
        extra_images=extra_images,
        sequence_config=settings.to_dict(),
        aria_orientation=str(orientation),
    )


def _check_view_images(capture: Path, image_dir: Path, images: dict[int, Path], bad: dict[str, str],
                       bad_frames: set[int]) -> tuple[int, int]:
    """Check every image of one view (``check_image``); record the bad ones in ``bad`` /
    ``bad_frames``. Returns the view's size: the most common size among its readable images
    (one odd-sized image is the bad one, whichever frame it is). CaptureFormatError when no
    image of the view is good."""
    sizes: dict[int, tuple[int, int]] = {}
    for frame, path in images.items():
        try:
            sizes[frame] = check_image(path)
        except CaptureFormatError as exc:
            bad[path.relative_to(capture).as_posix()] = exc.problem
            bad_frames.add(frame)
    if not sizes:
        raise CaptureFormatError(image_dir, f"no readable image in this view, e.g. {next(iter(images.values())).name}: "
                                 f"{bad[next(iter(images.values())).relative_to(capture).as_posix()]}")
    counts: dict[tuple[int, int], int] = {}
    for wh in sizes.values():
        counts[wh] = counts.get(wh, 0) + 1
    view_size = max(counts, key=lambda wh: (counts[wh], -min(f for f, s in sizes.items() if s == wh)))
    for frame, wh in sizes.items():
        if wh != view_size:
            path = images[frame]
            bad[path.relative_to(capture).as_posix()] = (
                f"image is {wh[0]}x{wh[1]}, the other images of this view are {view_size[0]}x{view_size[1]}")
            bad_frames.add(frame)
    return view_size


def _bad_images_text(bad: dict[str, str], limit: int = 10) -> str:
    shown = "; ".join(f"{path}: {problem}" for path, problem in sorted(bad.items())[:limit])
    more = f"; ... ({len(bad) - limit} more)" if len(bad) > limit else ""
    return f"{len(bad)} bad image(s): {shown}{more}"
