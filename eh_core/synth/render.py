"""Ray casting renderer (Embree through embreex, the backend trimesh's ray module uses).

Every pixel's ray comes from its camera's own ``unproject`` (pixel centres; NaN rays, outside the
lens' field of view, stay black), so fisheye images are exact to the camera model the pipeline
reads. The static set is intersected analytically (``StaticScene.intersect``: five planes); an
Embree scene holds the people of the current frame (one geometry per person, so Embree's
``geomID`` is the person index), and rays go no further into it than the static hit. The same
hits give, per view, the colour image, the owner of each pixel (person index or -1: a
silhouette map) and the depth buffer (distance along the ray).

Static cameras see the static set through the same rays every frame: its hits and colours are
cast once per camera (``StaticView``). Each frame, only the rays inside some person's projected
box (``regions``) are traced against the people.

A wearer's own head is transparent to the cameras of their own glasses: the glasses sit on the
face, so most rays start inside or just in front of the head mesh. Rays that hit the wearer's
head triangles are continued past the hit (a handful of times at most). The rest of the
wearer's body (hands, arms, legs, torso when looking down) is rendered, as a real Aria sees it.

Shading: Lambert with a fixed light (``scene.LIGHT_DIRECTION``), vertex normals interpolated
with Embree's barycentrics, per-vertex albedo (clothing colours); output is sRGB (gamma 2.2).
"""

from __future__ import annotations

import dataclasses
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh

from eh_core.cameras import CameraModel
from eh_core.synth.scene import StaticScene, lambert, sky_colour

MISS = -1  # owner of a pixel that shows the static set or the sky
# Embree releases the GIL while it traces, so a batch is split over this many threads (the
# results do not depend on the split: every ray is traced on its own).
RAY_THREADS = max(1, min(2, len(os.sched_getaffinity(0))))
_MIN_RAYS_PER_THREAD = 8192
_HIT_KEYS = ("u", "v", "tfar", "primID", "geomID")
_HEAD_PASSES = 8  # a ray crosses a closed head mesh at most a few times
_CONTINUE_EPS_M = 1e-4  # restart a continued ray this far past the hit (float32 self-hits)


@dataclasses.dataclass(frozen=True)
class CameraRays:
    """Precomputed rays of one camera's valid pixels (N = width * height pixels, M valid).

    valid        (N,) bool   the lens images this pixel (finite unproject), row-major
    index        (M,) int    flat pixel index of each valid ray
    position     (N,) int    position of each pixel in the valid list, -1 when invalid
    dirs_cam     (M, 3) float32 unit rays in the camera frame
    pixel_angle  (M,) float32 angle between the pixel's ray and its right neighbour's
                 (radians): the angular pixel size, for texture filtering
    """

    width: int
    height: int
    valid: np.ndarray
    index: np.ndarray
    position: np.ndarray
    dirs_cam: np.ndarray
    pixel_angle: np.ndarray


def camera_rays(model: CameraModel) -> CameraRays:
    """Unproject every pixel centre of ``model`` once."""
    w, h = model.width, model.height
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)
    dirs = model.unproject(pixels)
    valid = np.all(np.isfinite(dirs), axis=1)
    index = np.flatnonzero(valid)
    right = model.unproject(pixels[index] + [1.0, 0.0])
    angle = np.arccos(np.clip(np.einsum("ij,ij->i", dirs[index], right), -1.0, 1.0))
    fallback = np.nanmedian(angle) if angle.size else 0.0
    angle = np.where(np.isfinite(angle), angle, fallback).astype(np.float32)  # last column
    position = np.full(w * h, -1, dtype=np.int64)
    position[index] = np.arange(index.size)
    return CameraRays(w, h, valid, index, position, dirs[index].astype(np.float32), angle)


@dataclasses.dataclass(frozen=True)
class StaticView:
    """The static set as one camera at one pose sees it, per valid ray (M), and the world rays."""

    origins: np.ndarray  # (M, 3) float32
    dirs: np.ndarray  # (M, 3) float32 unit
    depth: np.ndarray  # (M,) float32, inf for sky
    colour: np.ndarray  # (M, 3) float32 linear RGB


@dataclasses.dataclass(frozen=True)
class PeopleFrame:
    """The people of one frame, ready for ray casting.

    vertices       list of (V, 3) float32 per person (world)
    faces          (F, 3) int32, shared
    normals        list of (V, 3) float32 unit vertex normals
    albedo         list of (V, 3) float32 linear RGB per vertex
    head_faces     list of (F,) bool: the face belongs to the person's head (for ego skipping)
    """

    scene: object
    vertices: list
    faces: np.ndarray
    normals: list
    albedo: list
    head_faces: list


@dataclasses.dataclass(frozen=True)
class ViewRender:
    """One rendered view (H x W).

    image   (H, W, 3) uint8 sRGB (RGB order), or (H, W) for a grey view
    owner   (H, W) int16 person index of the pixel, or MISS
    depth   (H, W) float32 distance along the pixel's ray to the first surface (inf: none)
    """

    image: np.ndarray
    owner: np.ndarray
    depth: np.ndarray


class Renderer:
    """Ray caster over a static scene plus per-frame people."""

    def __init__(self, scene: StaticScene) -> None:
        self.scene = scene
        self._normals = scene.normals

    # ------------------------------------------------------------------ static set
    def _cast_static(self, origins: np.ndarray, dirs: np.ndarray, rays: CameraRays):
        """(M,) depth (inf for sky) and (M, 3) linear colour of the static set per valid ray."""
        t, surface = self.scene.intersect(origins, dirs)
        sky = surface < 0
        with np.errstate(invalid="ignore"):
            points = origins + dirs * t[:, None]  # inf/nan on sky rays, never shaded
        cos_incidence = np.abs(_rowdot(dirs, self._normals[surface]))
        # Footprint across the foreshortened axis would blur oblique ground to mush (isotropic
        # mip-mapping); the geometric mean of the two axes keeps detail at slight aliasing.
        footprint = t * rays.pixel_angle / np.sqrt(np.maximum(cos_incidence, 0.05))
        colour = self.scene.shade(points, surface, footprint)
        colour[sky] = sky_colour(dirs[sky])
        return t, colour

    def static_view(self, rays: CameraRays, T_world_cam: np.ndarray) -> StaticView:
        """Cast a camera's rays at the static set (once for a static camera, every frame for ego)."""
        origins, dirs = _world_rays(rays, T_world_cam)
        depth, colour = self._cast_static(origins, dirs, rays)
        return StaticView(origins, dirs, depth, colour)

    # ------------------------------------------------------------------ people
    @staticmethod
    def people_frame(
        vertices: list, faces: np.ndarray, albedo: list, head_faces: list
    ) -> PeopleFrame:
        """Build the Embree scene of one frame's people (geometry i = person i)."""
        scene = rtcore_scene.EmbreeScene()
        normals = []
        for v in vertices:
            v32 = np.ascontiguousarray(v, dtype=np.float32)
            TriangleMesh(scene, v32, faces)
            normals.append(vertex_normals(v32, faces))
        return PeopleFrame(scene, list(vertices), faces, normals, list(albedo), list(head_faces))

    def render(
        self,
        rays: CameraRays,
        T_world_cam: np.ndarray,
        people: PeopleFrame | None,
        *,
        static: StaticView | None = None,
        regions: list | None = None,
        wearer: int | None = None,
        gain: float = 1.0,
        grey: bool = False,
    ) -> ViewRender:
        """Render one view.

        rays         the camera's precomputed rays
        T_world_cam  (4, 4) camera pose
        people       this frame's people (None: the static set only)
        static       this camera's static hits at this pose (a static camera's, cast once);
                     cast now when None
        regions      per person, the pixels where it can appear: ``(x0, y0, x1, y1)`` (its
                     projected vertices' box grown a little, ``annotate.ProjectedPerson.region``),
                     ``None`` for anywhere, or ``False`` for nowhere. Rays outside every region
                     skip the people.
        wearer       person index whose head is transparent (the glasses' own wearer)
        gain         exposure multiplier (auto-exposure differences between cameras)
        grey         output luminance, (H, W) (SLAM cameras)
        """
        if static is None:
            static = self.static_view(rays, T_world_cam)
        depth = static.depth.copy()
        colour = static.colour.copy()
        owner = np.full(len(depth), MISS, dtype=np.int16)
        if people is not None and people.vertices:
            rows = _candidate_rays(rays, regions)
            if rows.size:
                self._cast_people(people, static.origins[rows], static.dirs[rows], rows, depth, colour,
                                  owner, wearer)
        if grey:
            colour = colour[:, 0:1] * 0.299 + colour[:, 1:2] * 0.587 + colour[:, 2:3] * 0.114
        h, w = rays.height, rays.width
        image = np.zeros((h * w, colour.shape[1]), dtype=np.uint8)
        image[rays.index] = encode_srgb(colour, gain)
        owner_map = np.full(h * w, MISS, dtype=np.int16)
        owner_map[rays.index] = owner
        depth_map = np.full(h * w, np.inf, dtype=np.float32)
        depth_map[rays.index] = depth
        image = image.reshape(h, w) if grey else image.reshape(h, w, 3)
        return ViewRender(image, owner_map.reshape(h, w), depth_map.reshape(h, w))

    def _cast_people(self, people, o32, d32, idx, depth, colour, owner, wearer) -> None:
        far = np.minimum(depth[idx], np.float32(1e30))
        hit = cast(people.scene, o32, d32, far)
        geom, prim, t, u, v = (hit[k].copy() for k in ("geomID", "primID", "tfar", "u", "v"))
        if wearer is not None:
            offset = np.zeros(len(idx), dtype=np.float32)  # distance already travelled
            for _ in range(_HEAD_PASSES):
                own = np.flatnonzero(geom == wearer)
                own = own[people.head_faces[wearer][prim[own]]]
                if own.size == 0:
                    break
                offset[own] += t[own] + _CONTINUE_EPS_M
                o2 = o32[own] + d32[own] * offset[own, None]
                again = cast(people.scene, o2, d32[own], (far[own] - offset[own]).clip(min=0))
                geom[own], prim[own] = again["geomID"], again["primID"]
                t[own], u[own], v[own] = again["tfar"], again["u"], again["v"]
            t = t + offset
        for person in range(len(people.vertices)):
            rows = np.flatnonzero(geom == person)
            if rows.size == 0:
                continue
            faces = people.faces[prim[rows]]
            bu, bv = u[rows, None], v[rows, None]
            bw = 1.0 - bu - bv
            n = people.normals[person]
            normal = bw * n[faces[:, 0]] + bu * n[faces[:, 1]] + bv * n[faces[:, 2]]
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
            facing = _rowdot(normal, d32[rows]) > 0
            normal[facing] *= -1.0  # two-sided: light the side the ray sees
            a = people.albedo[person]
            albedo = bw * a[faces[:, 0]] + bu * a[faces[:, 1]] + bv * a[faces[:, 2]]
            pixel = idx[rows]
            colour[pixel] = albedo * lambert(normal)
            depth[pixel] = t[rows]
            owner[pixel] = person


_pool: ThreadPoolExecutor | None = None


def cast(scene, origins: np.ndarray, dirs: np.ndarray, far: np.ndarray | None = None) -> dict:
    """First hits of (N, 3) float32 rays: dict of (N,) ``u, v, tfar, primID, geomID``.

    ``far`` (N,) limits each ray (a miss reports ``tfar = far``, ``primID = geomID = -1``).
    """
    global _pool
    n = len(origins)
    far = np.full(n, 1e30, dtype=np.float32) if far is None else np.ascontiguousarray(far, np.float32)
    if RAY_THREADS == 1 or n < 2 * _MIN_RAYS_PER_THREAD:
        hit = scene.run(origins, dirs, dists=far.copy(), output=1)
        return {k: hit[k] for k in _HIT_KEYS}
    if _pool is None:
        _pool = ThreadPoolExecutor(RAY_THREADS, thread_name_prefix="eh-rays")
    bounds = np.linspace(0, n, RAY_THREADS + 1).astype(int)
    parts = list(_pool.map(
        lambda ab: scene.run(np.ascontiguousarray(origins[ab[0]:ab[1]]), np.ascontiguousarray(dirs[ab[0]:ab[1]]),
                             dists=far[ab[0]:ab[1]].copy(), output=1),
        zip(bounds[:-1], bounds[1:]),
    ))
    return {k: np.concatenate([p[k] for p in parts]) for k in _HIT_KEYS}


def _candidate_rays(rays: CameraRays, regions: list | None) -> np.ndarray:
    """Positions (in the valid-ray list) of rays inside any person's region (all without regions)."""
    if regions is None or any(r is None for r in regions):
        return np.arange(rays.index.size)
    mask = np.zeros((rays.height, rays.width), dtype=bool)
    for region in regions:
        if region is False:
            continue
        x0, y0, x1, y1 = region
        c0, r0 = max(int(np.floor(x0)), 0), max(int(np.floor(y0)), 0)
        c1, r1 = min(int(np.ceil(x1)), rays.width - 1), min(int(np.ceil(y1)), rays.height - 1)
        mask[r0 : r1 + 1, c0 : c1 + 1] = True
    positions = rays.position[mask.ravel()]
    return positions[positions >= 0]


def _world_rays(rays: CameraRays, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) float32 origins and unit directions in the world of every valid ray."""
    R = np.asarray(T_world_cam[:3, :3], dtype=np.float32)
    d = rays.dirs_cam
    # Three broadcast multiply-adds instead of d @ R.T: BLAS gemm with an inner dimension of 3
    # is slower, and much slower when its threads compete for the two shared cores.
    dirs = d[:, 0:1] * R[:, 0] + d[:, 1:2] * R[:, 1] + d[:, 2:3] * R[:, 2]
    origins = np.empty_like(dirs)
    origins[:] = np.asarray(T_world_cam[:3, 3], dtype=np.float32)
    return origins, dirs


def _rowdot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) row-wise dot products of two (N, 3) arrays."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(V, 3) float32 unit vertex normals: area-weighted sums of the adjacent face normals.

    Written with bincount (a few ms for Anny's 27k triangles) rather than trimesh's
    vertex_normals, which builds a sparse matrix per mesh: this runs once per person per frame.
    """
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[faces[:, 0]], v[faces[:, 1]], v[faces[:, 2]]
    face_normal = np.cross(b - a, c - a)  # length = 2 x area: area weighting
    out = np.zeros((len(v), 3))
    for corner in range(3):
        for axis in range(3):
            out[:, axis] += np.bincount(faces[:, corner], weights=face_normal[:, axis], minlength=len(v))
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-20)
    return out.astype(np.float32)


_SRGB_STEPS = 4096
# Linear -> 8-bit sRGB (gamma 2.2) through a 12-bit table: np.power on every pixel is slower.
_SRGB_TABLE = np.round(255.0 * np.linspace(0.0, 1.0, _SRGB_STEPS) ** (1.0 / 2.2)).astype(np.uint8)


def encode_srgb(linear: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """(N, C) linear colour in [0, 1] (times an exposure ``gain``) -> (N, C) uint8 sRGB."""
    index = np.clip(linear * np.float32(gain * (_SRGB_STEPS - 1)) + np.float32(0.5), 0, _SRGB_STEPS - 1)
    return _SRGB_TABLE[index.astype(np.int32)]
