"""Ground-truth 2D annotations of one rendered view: boxes, joints and visibility per person.

Everything is measured on the same render the image comes from:
  * ``box_visible``: extent of the person's pixels in the owner map (the rendered silhouette),
    from the outermost pixel centres +-0.5 (pixel edges);
  * ``box_full``: extent of all the person's mesh vertices projected by the camera model
    (amodal: ignores occlusion and the image border);
  * ``visible_fraction``: of the person's clearly camera-facing vertices (a fixed subsample;
    normal within 72 deg of the viewing direction), the share that project into the image and
    pass the depth test against the depth buffer in their 3x3 pixel neighbourhood (1 pixel of
    slack for rounding; a vertex hidden by another person fails on all nine);
  * joint visibility: the joint projects into the image, and the pixel it lands on shows this
    person no nearer than ``depth - JOINT_DEPTH_TOLERANCE_M`` (joints lie inside the body), or
    shows the static set / sky beyond the joint; a pixel owned by another person occludes it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from eh_core.cameras import PosedCamera
from eh_core.synth.render import MISS, ViewRender

# A joint sits up to ~15 cm beneath the body surface that hides it from a camera (hip joints
# under the belly or buttocks, shoulders under the deltoid): the first surface on its pixel may
# be that much nearer and the joint still counts as seen. Larger would let a forearm held in
# front of the chest leave the chest's joints "visible"; smaller would hide hips seen from front.
JOINT_DEPTH_TOLERANCE_M = 0.15
# A vertex is on the surface: the first hit near its pixel may be nearer only by the surface's
# slope across a pixel (a few cm for the facing vertices tested).
VERTEX_DEPTH_TOLERANCE_M = 0.05
VISIBILITY_SAMPLES = 800  # camera-facing test uses about this many vertices per person (+-2 %)


@dataclasses.dataclass(frozen=True)
class ProjectedPerson:
    """One person's mesh vertices seen by one camera.

    pixels    (V, 2) projections (NaN where the lens does not image the vertex)
    finite    (V,) bool: imaged
    inside    (V,) bool: imaged inside the image rectangle
    box       (4,) ``[x0, y0, x1, y1]`` of the imaged vertices (NaN when none)
    """

    pixels: np.ndarray
    finite: np.ndarray
    inside: np.ndarray
    box: np.ndarray

    @property
    def region(self):
        """Where the person's pixels can be, for ``Renderer.render(regions=...)``: the box grown
        by 2 pixels (under these lenses a 1-2 cm triangle's edges bulge far less than a pixel
        beyond its corners' box), ``None`` (anywhere) when only some vertices are imaged (the
        body crosses the camera plane or the lens' field-of-view limit), ``False`` (nowhere)
        when none is or none lands inside the image."""
        if not self.inside.any():
            return False if self.finite.all() or not self.finite.any() else None
        if not self.finite.all():
            return None
        return (self.box[0] - 2.0, self.box[1] - 2.0, self.box[2] + 2.0, self.box[3] + 2.0)


def project_people(camera: PosedCamera, vertices: list, corners: list | None = None) -> list[ProjectedPerson]:
    """Project every person's (V, 3) world vertices.

    corners  per person the (8, 3) corners of its vertices' bounding box (``box_corners``; once
             per frame): a body entirely behind the camera plane is not projected
    """
    out = []
    for k, verts in enumerate(vertices):
        if corners is not None and np.all(corners[k] @ camera.R[2] + camera.t[2] <= 0):
            nan = np.full((len(verts), 2), np.nan)
            none = np.zeros(len(verts), dtype=bool)
            out.append(ProjectedPerson(nan, none, none, np.full(4, np.nan)))
            continue
        pix = project(camera, verts)
        u, v = pix[:, 0], pix[:, 1]
        finite = np.isfinite(u)  # the models return NaN in both coordinates together
        inside = finite & (u >= -0.5) & (u <= camera.width - 0.5) & (v >= -0.5) & (v <= camera.height - 0.5)
        if finite.any():
            fu, fv = u[finite], v[finite]
            box = np.array([fu.min(), fv.min(), fu.max(), fv.max()])
        else:
            box = np.full(4, np.nan)
        out.append(ProjectedPerson(pix, finite, inside, box))
    return out


def box_corners(verts: np.ndarray) -> np.ndarray:
    """(8, 3) corners of the axis-aligned bounding box of (V, 3) points."""
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    return np.stack(np.meshgrid(*zip(lo, hi), indexing="ij"), axis=-1).reshape(-1, 3)


def annotate_view(
    view: str,
    frame: int,
    camera: PosedCamera,
    render: ViewRender,
    vertices: list,
    projected: list,
    normals: list,
    joints: np.ndarray,
    exclude: int | None = None,
) -> list[dict]:
    """Rows (dicts) of GTBoxes2D + GTJoints2D for every person the view can see.

    vertices   list of (V, 3) world vertices per person (this frame)
    projected  list of ProjectedPerson (``project_people``)
    normals    list of (V, 3) unit vertex normals
    joints     (P, 17, 3) world COCO-17 joints
    exclude    person not annotated in this view (the wearer in their own glasses' views)
    """
    rows = []
    width, height = camera.width, camera.height
    centre = camera.center
    silhouette_boxes = _silhouette_boxes(render.owner, len(vertices))
    for person, verts in enumerate(vertices):
        if person == exclude:
            continue
        seen = projected[person]
        if not seen.inside.any():
            continue
        box_full = seen.box
        truncated = bool(
            not seen.finite.all() or box_full[0] < -0.5 or box_full[1] < -0.5
            or box_full[2] > width - 0.5 or box_full[3] > height - 0.5
        )
        box_visible, count = silhouette_boxes[person]
        fraction = _visible_fraction(verts, normals[person], seen.pixels, seen.inside, centre, render,
                                     person)

        jpix = project(camera, joints[person])
        jdepth = np.linalg.norm(joints[person] - centre, axis=1)
        jin = np.all(np.isfinite(jpix), axis=1) & camera.model.is_in_image(jpix)
        jvis = np.zeros(17, dtype=bool)
        if jin.any():
            u, v = _pixel_index(jpix[jin], width, height)
            owner = render.owner[v, u]
            depth = render.depth[v, u]
            own = (owner == person) & (depth >= jdepth[jin] - JOINT_DEPTH_TOLERANCE_M)
            background = (owner == MISS) & (depth >= jdepth[jin])
            jvis[jin] = own | background
        rows.append(
            dict(
                view=view, frame=frame, person_id=person, box_visible=box_visible, box_full=box_full,
                visible_pixels=count, visible_fraction=fraction, truncated=truncated,
                joints=jpix, depth=jdepth, in_image=jin, visible=jvis,
            )
        )
    return rows


def project(camera: PosedCamera, points: np.ndarray) -> np.ndarray:
    """``camera.world_to_pixel`` with the rigid transform written out (BLAS gemm with an inner
    dimension of 3 is slow when its threads compete for the shared cores)."""
    R, t = camera.R, camera.t
    p = np.asarray(points, dtype=np.float64)
    cam = p[:, 0:1] * R[:, 0] + p[:, 1:2] * R[:, 1] + p[:, 2:3] * R[:, 2] + t
    return camera.model.project(cam)


def _silhouette_boxes(owner: np.ndarray, num_people: int) -> list[tuple[np.ndarray, int]]:
    """Per person: (4,) box of its pixels (pixel edges; NaN when none) and the pixel count."""
    flat = owner.ravel()
    idx = np.flatnonzero(flat >= 0)
    label = flat[idx]
    ys, xs = np.divmod(idx, owner.shape[1])
    out = []
    for person in range(num_people):
        sel = label == person
        if not sel.any():
            out.append((np.full(4, np.nan), 0))
            continue
        x, y = xs[sel], ys[sel]
        out.append((np.array([x.min() - 0.5, y.min() - 0.5, x.max() + 0.5, y.max() + 0.5]), int(sel.sum())))
    return out


def _pixel_index(pix: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Nearest pixel (column, row) of in-image pixel coordinates."""
    u = np.clip(np.rint(pix[:, 0]).astype(np.int64), 0, width - 1)
    v = np.clip(np.rint(pix[:, 1]).astype(np.int64), 0, height - 1)
    return u, v


def _visible_fraction(verts, normals, pix, inside, centre, render, person) -> float:
    step = max(1, len(verts) // VISIBILITY_SAMPLES)
    sample = np.arange(0, len(verts), step)
    to_camera = centre - verts[sample]
    dist_all = np.linalg.norm(to_camera, axis=1)
    # Clearly camera-facing vertices only (cos > 0.3): at grazing angles the surface's own
    # neighbouring pixels are nearer than the vertex by more than any sane tolerance.
    facing = np.einsum("ij,ij->i", normals[sample], to_camera) > 0.3 * dist_all
    candidates = sample[facing]
    if candidates.size == 0:
        return 0.0
    seen = candidates[inside[candidates]]
    if seen.size == 0:
        return 0.0
    dist = np.linalg.norm(verts[seen] - centre, axis=1)
    height, width = render.depth.shape
    ok = np.zeros(len(seen), dtype=bool)
    # Seen when any pixel of its 3x3 neighbourhood shows this person (or the background) no
    # nearer than the vertex: robust to rounding the projection to one pixel.
    for du in (-1, 0, 1):
        for dv in (-1, 0, 1):
            u, v = _pixel_index(pix[seen] + (du, dv), width, height)
            owner = render.owner[v, u]
            ok |= (render.depth[v, u] >= dist - VERTEX_DEPTH_TOLERANCE_M) & ((owner == person) | (owner == MISS))
    return float(ok.sum() / candidates.size)
