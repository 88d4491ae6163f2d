"""Thumbnails for the UI: an image with projected cylinders and boxes drawn in per-person colours.

Colours are fixed per person id (the official EgoHumans palette order: blue, green, red,
yellow, purple, orange, cyan, light green; BGR), so a person looks the same in every stage's
figures. Everything returns PNG bytes (``cv2.imencode``).
"""

from __future__ import annotations

import cv2
import numpy as np

from eh_core.cameras import PosedCamera

PALETTE_BGR = [(204, 0, 0), (0, 204, 0), (0, 0, 204), (52, 219, 235), (204, 0, 102),
               (51, 153, 255), (204, 204, 0), (144, 238, 144)]


def person_colour(person: int) -> tuple[int, int, int]:
    """BGR colour of a person id (the palette repeats after 8 ids)."""
    return PALETTE_BGR[int(person) % len(PALETTE_BGR)]


def _polyline(image: np.ndarray, pixels: np.ndarray, colour, thickness: int) -> None:
    """Draw the finite runs of an (S, 2) pixel polyline (NaN breaks it: behind the lens)."""
    finite = np.all(np.isfinite(pixels), axis=1)
    run: list[np.ndarray] = []
    for ok, p in zip(finite, pixels):
        if ok:
            run.append(p)
        elif len(run) > 1:
            cv2.polylines(image, [np.round(np.array(run)).astype(np.int32)], False, colour, thickness, cv2.LINE_AA)
            run = []
        else:
            run = []
    if len(run) > 1:
        cv2.polylines(image, [np.round(np.array(run)).astype(np.int32)], False, colour, thickness, cv2.LINE_AA)


def draw_cylinder(image: np.ndarray, camera: PosedCamera, center_bottom: np.ndarray, axis: np.ndarray,
                  radius: float, height: float, colour, thickness: int = 1, segments: int = 32) -> None:
    """Draw a cylinder's two rims and four vertical edges into ``image`` (in place)."""
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    angles = np.linspace(0, 2 * np.pi, segments + 1)
    ring = radius * (np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v)
    bottom = np.asarray(center_bottom, np.float64) + ring
    top = bottom + height * axis
    _polyline(image, camera.world_to_pixel(bottom), colour, thickness)
    _polyline(image, camera.world_to_pixel(top), colour, thickness)
    for k in range(0, segments, segments // 4):
        edge = np.linspace(bottom[k], top[k], 8)
        _polyline(image, camera.world_to_pixel(edge), colour, thickness)


def draw_box(image: np.ndarray, box: np.ndarray, colour, label: str = "", thickness: int = 2,
             dashed: bool = False) -> None:
    """Draw a ``[x0, y0, x1, y1]`` box (project pixels) with an optional label (in place)."""
    x0, y0, x1, y1 = (int(round(float(c))) for c in box)
    if dashed:  # unrefined proposals: dashed, so refined boxes stand out
        for a, b in (((x0, y0), (x1, y0)), ((x1, y0), (x1, y1)), ((x1, y1), (x0, y1)), ((x0, y1), (x0, y0))):
            n = max(2, int(np.hypot(b[0] - a[0], b[1] - a[1]) // 6))
            pts = np.linspace(a, b, n).round().astype(int)
            for p, q in zip(pts[0::2], pts[1::2]):
                cv2.line(image, tuple(map(int, p)), tuple(map(int, q)), colour, thickness)
    else:
        cv2.rectangle(image, (x0, y0), (x1, y1), colour, thickness)
    if label:
        cv2.putText(image, label, (x0 + 2, max(y0 - 3, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)


def encode_png(image: np.ndarray, max_width: int = 384) -> bytes:
    """PNG bytes of ``image``, downscaled to at most ``max_width`` pixels wide (UI metadata size)."""
    if image.shape[1] > max_width:
        scale = max_width / image.shape[1]
        image = cv2.resize(image, (max_width, max(1, round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise ValueError("cv2.imencode failed to write a PNG")
    return data.tobytes()


def annotated_view(image: np.ndarray, camera: PosedCamera | None = None, cylinders=None,
                   boxes=None, max_width: int = 384) -> bytes:
    """PNG of ``image`` (BGR or grey) with ``cylinders`` (rows: person, center_bottom, axis,
    radius, height) through ``camera`` and ``boxes`` (rows: person, box (4,), refined bool)."""
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    for person, center_bottom, axis, radius, height in (cylinders or []):
        if camera is not None:
            draw_cylinder(canvas, camera, center_bottom, axis, radius, height, person_colour(person))
    for person, box, refined in (boxes or []):
        draw_box(canvas, box, person_colour(person), label=str(int(person)), dashed=not refined)
    return encode_png(canvas, max_width)


def thumbnail_view_image(manifest, view: str | None = None, frame: int | None = None) -> tuple[np.ndarray, str, int]:
    """The (H, W, 3) BGR image a thumbnail is drawn on, with its view and frame (default: the first
    exo camera at the middle frame). Raises ValueError naming the image when it cannot be read."""
    from pathlib import Path

    views = [str(v) for v in manifest.view]
    view = view or (manifest.exo_cameras[0] if manifest.exo_cameras else views[0])
    frame = int(frame if frame is not None else manifest.frames[len(manifest.frames) // 2])
    path = Path(manifest.root) / str(manifest.image_dir[views.index(view)]) / f"{frame:05d}.jpg"
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise ValueError(f"{path}: cannot be read as an image for the thumbnail")
    return image, view, frame


def boxes_thumbnail(manifest, poses, cylinders, boxes, view: str | None = None,
                    frame: int | None = None, max_width: int = 384) -> tuple[bytes, str, int]:
    """PNG of one view and frame (default: the first exo camera at the middle frame) with the
    cylinders (thin) and boxes (thick; dashed = unrefined proposal) of that frame drawn.
    Returns (png, view, frame). Raises ValueError naming the image when it cannot be read."""
    image, view, frame = thumbnail_view_image(manifest, view, frame)
    row = [str(v) for v in manifest.view].index(view)
    camera = poses.posed_camera(view, frame)
    device = str(manifest.device[row])
    cyl_rows = [i for i in cylinders.at_frame(frame) if cylinders.device[i] != device]
    cyl = [(cylinders.person[i], cylinders.center_bottom[i], cylinders.axis[i], cylinders.radius[i],
            cylinders.height[i]) for i in cyl_rows]
    rows = np.flatnonzero((boxes.view == view) & (boxes.frame == frame) & boxes.visible)
    bx = [(boxes.person[i], boxes.boxes[i], bool(boxes.matched[i])) for i in rows]
    return annotated_view(image, camera, cyl, bx, max_width), view, frame


def draw_meshes(image: np.ndarray, camera: PosedCamera, meshes, alpha: float = 0.7) -> None:
    """Draw triangle meshes filled and shaded into ``image`` (in place), blended at ``alpha``.

    ``meshes``: rows (person, vertices (V, 3) world, faces (F, 3)), each in its person's colour.
    Triangles of all meshes are drawn far to near (painter's algorithm, by mean camera depth:
    OpenCV has no z-buffer, and at thumbnail size the ordering errors of intersecting triangles
    are invisible), shaded by |cos| of the face normal to the viewing ray so the body's form
    reads. Triangles with a vertex behind the camera or outside the lens are left out.
    """
    polys, depth, colours = [], [], []
    for person, vertices, faces in meshes:
        vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
        cam = camera.world_to_camera(vertices)
        pix = camera.world_to_pixel(vertices)
        tri_cam, tri_pix = cam[faces], pix[faces]  # (F, 3, 3), (F, 3, 2)
        ok = np.isfinite(tri_pix).all((1, 2)) & (tri_cam[..., 2] > 0).all(1)
        normal = np.cross(tri_cam[ok, 1] - tri_cam[ok, 0], tri_cam[ok, 2] - tri_cam[ok, 0])
        centre = tri_cam[ok].mean(1)
        cos = np.abs((normal * centre).sum(1)) / np.maximum(np.linalg.norm(normal, axis=1) * np.linalg.norm(centre, axis=1), 1e-12)
        shade = 0.35 + 0.65 * cos
        polys.append(tri_pix[ok])
        depth.append(centre[:, 2])
        colours.append(shade[:, None] * np.asarray(person_colour(person), np.float64)[None])
    if not polys:
        return
    polys, depth, colours = np.concatenate(polys), np.concatenate(depth), np.concatenate(colours)
    # Fixed-point vertices (4 fractional bits) keep sub-pixel triangles from vanishing.
    fixed = np.round(polys * 16).astype(np.int32)
    overlay = image.copy()
    for i in np.argsort(-depth):  # cv2 fills one polygon per colour; each triangle has its own
        cv2.fillConvexPoly(overlay, fixed[i], tuple(float(c) for c in colours[i]), cv2.LINE_8, 4)
    mask = np.zeros(image.shape[:2], np.uint8)
    cv2.fillPoly(mask, list(fixed), 255, cv2.LINE_8, 4)  # where any triangle lies: one call
    drawn = mask > 0
    image[drawn] = (alpha * overlay[drawn] + (1 - alpha) * image[drawn]).round().astype(image.dtype)
