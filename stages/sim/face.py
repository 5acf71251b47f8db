"""Draw a head: the MediaPipe canonical face mesh textured with a public-domain face photo.

Texture: `skimage.data.astronaut()` (NASA portrait of Eileen Collins, public domain). Each of
the mesh's 468 vertices takes as texture coordinate the pixel where MediaPipe's FaceMesh V2
(face_landmarks_detector.tflite inside .assets/face_landmarker.task, run through cv2.dnn) puts
that landmark on the photo. `python -m stages.sim.face` measures them (crop around the face with
a 1.5x margin, 256x256 RGB in [0, 1], three re-centring passes) and writes
stages/sim/astronaut_landmarks.csv, which is committed so rendering needs no model and the
texture map never changes with the OpenCV build.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from stages.core.assets import FACE_LANDMARKER, canonical_face
from stages.core.assets import path as asset_path
from stages.core.geometry import FRONTAL
from stages.sim.composite import over

LANDMARK_CSV = Path(__file__).with_name("astronaut_landmarks.csv")
HAIR_BGR = (38, 62, 92)  # dark brown
_SHIFT = 4  # fixed-point bits for sub-pixel polygon filling
_SKULL_CENTER_CM = np.array([0.0, 2.0, -6.5])  # canonical face frame
_SKULL_RADII_CM = np.array([8.4, 11.0, 10.0])


def _astronaut_bgr() -> np.ndarray:
    from skimage import data

    return np.ascontiguousarray(cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2BGR))


def measure_texture_landmarks() -> np.ndarray:
    """Run FaceMesh V2 on the astronaut photo; return (468, 2) landmark pixels (x, y)."""
    with zipfile.ZipFile(asset_path(FACE_LANDMARKER)) as zf:
        model = zf.read("face_landmarks_detector.tflite")
    net = cv2.dnn.readNetFromTFLite(np.frombuffer(model, dtype=np.uint8))
    rgb = cv2.cvtColor(_astronaut_bgr(), cv2.COLOR_BGR2RGB)

    def run(x0: int, y0: int, s: int) -> np.ndarray:
        crop = cv2.resize(rgb[y0 : y0 + s, x0 : x0 + s], (256, 256), interpolation=cv2.INTER_AREA)
        net.setInput((crop.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy())
        out = net.forward(net.getUnconnectedOutLayersNames())[0].reshape(-1, 3)
        return out[:468, :2] * (s / 256.0) + np.array([x0, y0])

    pts = run(130, 30, 190)  # a first box around the face, by eye
    for _ in range(3):
        c = (pts.min(0) + pts.max(0)) / 2
        s = round(float((pts.max(0) - pts.min(0)).max()) * 1.5)
        pts = run(round(c[0] - s / 2), round(c[1] - s / 2), s)
    return pts


@cache
def texture_landmarks() -> np.ndarray:
    """Return the committed (468, 2) texture coordinates in astronaut-photo pixels."""
    return np.loadtxt(LANDMARK_CSV, delimiter=",", comments="#", dtype=np.float64)


@dataclass(frozen=True)
class FaceModel:
    """Everything drawing needs, built once per process."""

    vertices_m: np.ndarray  # (468, 3) canonical face, metres, FRONTAL applied (camera axes)
    triangles: np.ndarray  # (T, 3) int32
    texture: np.ndarray  # (H, W, 3) uint8 BGR photo
    tex_xy: np.ndarray  # (468, 2) float64 photo pixels
    front_sign: float  # sign of a front-facing triangle's screen area
    skin_bgr: tuple[int, int, int]
    skull_m: np.ndarray  # (S, 3) points on the skull ellipsoid, metres, camera axes
    tex_tri: np.ndarray  # (T, 3, 2) float64 photo pixels of each triangle's corners
    normals_m: np.ndarray  # (T, 3) unit triangle normals, camera axes (as vertices_m)


@cache
def face_model() -> FaceModel:
    """Build the textured mesh (cached per process)."""
    mesh = canonical_face()
    verts = (FRONTAL @ mesh.vertices.T).T / 100.0
    tri = mesh.triangles.astype(np.int32)
    # frontal view: image x = X, image y = Y (camera axes), so the signed area's sign is the winding
    p = verts[:, :2]
    area = _signed_area(p[tri])
    tex = _astronaut_bgr()
    xy = texture_landmarks()
    cheeks = [50, 280, 205, 425]  # cheek landmarks: the photo's skin colour
    patch = [
        tex[int(y) - 3 : int(y) + 4, int(x) - 3 : int(x) + 4].reshape(-1, 3) for x, y in xy[cheeks]
    ]
    skin = np.median(np.concatenate(patch), axis=0)
    th, ph = np.meshgrid(np.linspace(0, np.pi, 13), np.linspace(0, 2 * np.pi, 24, endpoint=False))
    unit = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1).reshape(
        -1, 3
    )
    skull = (FRONTAL @ (unit * _SKULL_RADII_CM + _SKULL_CENTER_CM).T).T / 100.0
    return FaceModel(
        vertices_m=verts,
        triangles=tri,
        texture=tex,
        tex_xy=xy,
        front_sign=float(np.sign(np.median(area))),
        skin_bgr=(int(skin[0]), int(skin[1]), int(skin[2])),
        skull_m=skull,
        tex_tri=xy[tri],
        normals_m=_unit_normals(verts[tri]),
    )


def _unit_normals(v: np.ndarray) -> np.ndarray:
    """Return the unit normals (T, 3) of triangles (T, 3, 3)."""
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return np.asarray(n / (np.linalg.norm(n, axis=1, keepdims=True) + 1e-12))


def _signed_area(t: np.ndarray) -> np.ndarray:
    """Return twice the signed area of triangles (T, 3, 2)."""
    a, b, c = t[:, 0], t[:, 1], t[:, 2]
    return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])


def _project(pts: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Project camera-frame points (N, 3) metres to pixels (N, 2)."""
    z = np.maximum(pts[:, 2], 1e-6)
    return np.stack([k[0, 0] * pts[:, 0] / z + k[0, 2], k[1, 1] * pts[:, 1] / z + k[1, 2]], -1)


def _fixed(pts: np.ndarray) -> np.ndarray:
    return np.round(pts * (1 << _SHIFT)).astype(np.int32)


def face_points(r_head: np.ndarray, t_m: np.ndarray) -> np.ndarray:
    """Return the 468 mesh vertices in the camera frame (metres) at head rotation r_head."""
    return face_model().vertices_m @ np.asarray(r_head).T + np.asarray(t_m)


SHIRT_BGR = (120, 72, 40)


def draw_body(
    frame: np.ndarray,
    neck_top: np.ndarray,
    torso_top: np.ndarray,
    k: np.ndarray,
    skin: tuple[int, int, int],
) -> None:
    """Draw shoulders (shirt) and neck; points in the camera frame, metres (y down)."""
    f = k[0, 0]
    a, b = _project(np.stack([neck_top, torso_top]), k)
    zt = torso_top[2]
    half_sh = 0.21 * f / zt
    drop = 0.05 * f / zt
    bottom = frame.shape[0] + 40
    body = np.array(
        [
            [b[0] - half_sh, b[1] + drop],
            [b[0] - 0.6 * half_sh, b[1] - 0.3 * drop],
            [b[0] + 0.6 * half_sh, b[1] - 0.3 * drop],
            [b[0] + half_sh, b[1] + drop],
            [b[0] + 1.1 * half_sh, bottom],
            [b[0] - 1.1 * half_sh, bottom],
        ]
    )
    cv2.fillPoly(frame, [_fixed(body)], SHIRT_BGR, cv2.LINE_AA, _SHIFT)
    wn = 0.055 * f / zt
    neck = np.array(
        [[a[0] - wn, a[1]], [a[0] + wn, a[1]], [b[0] + 1.2 * wn, b[1]], [b[0] - 1.2 * wn, b[1]]]
    )
    cv2.fillConvexPoly(frame, _fixed(neck), tuple(int(0.85 * c) for c in skin), cv2.LINE_AA, _SHIFT)


_LIGHT = np.array([-0.35, -0.45, -0.82])  # toward the light: above-left of the camera


def _texture_table(p: np.ndarray, tex: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Return (T + 1, 7) float32: each triangle's affine map ROI pixel -> photo pixel and shade.

    p: (T, 3, 2) screen corners in ROI pixels, tex: (T, 3, 2) their photo pixels, normals:
    (T, 3) unit normals in the camera frame. Row i: a00 a01 a02 a10 a11 a12 (photo = A @
    (x, y, 1)) and a Lambert factor for the normal turned toward the camera; the last row, for
    pixels of no triangle, is zeros. Degenerate triangles get a meaningless row (never drawn).
    """
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    det[det == 0] = 1.0
    adj = np.stack([np.stack([e2[:, 1], -e2[:, 0]], 1), np.stack([-e1[:, 1], e1[:, 0]], 1)], 1)
    d = np.stack([tex[:, 1] - tex[:, 0], tex[:, 2] - tex[:, 0]], 2)  # (T, 2, 2) columns
    lin = d @ adj / det[:, None, None]  # photo = lin @ (x, y) + off
    off = tex[:, 0] - (lin @ p[:, 0, :, None])[..., 0]
    n = normals * -np.sign(normals[:, 2:3] + 1e-12)  # toward the camera
    out = np.zeros((p.shape[0] + 1, 7), dtype=np.float32)
    out[:-1, 0:2], out[:-1, 2] = lin[:, 0], off[:, 0]
    out[:-1, 3:5], out[:-1, 5] = lin[:, 1], off[:, 1]
    out[:-1, 6] = 0.72 + 0.33 * np.clip(n @ _LIGHT, 0.0, 1.0)
    return out


@dataclass(frozen=True)
class FaceSprite:
    """The textured mesh rendered at one pose, as a patch to lay over a frame."""

    x0: int  # the patch's top-left pixel in the frame
    y0: int
    bgra: np.ndarray  # (h, w, 4) uint8, premultiplied: alpha 255 on the face, 0 elsewhere
    uv: np.ndarray  # (468, 2) the vertices' pixels at this pose
    r_head: np.ndarray  # (3, 3) the head rotation of this pose
    whole: bool  # the patch is not cut by the frame's border


def render_face(
    r_head: np.ndarray, t_m: np.ndarray, k: np.ndarray, shape: tuple[int, int]
) -> FaceSprite | None:
    """Render the textured face mesh at a pose for a frame of `shape` (h, w); None if unseen."""
    m = face_model()
    h, w = shape
    rt = np.asarray(r_head, dtype=np.float64)
    vc = m.vertices_m @ rt.T + np.asarray(t_m, dtype=np.float64)  # (468, 3) camera frame
    uv = _project(vc, k)
    tri = m.triangles
    pt = uv[tri]  # (T, 3, 2)
    area = _signed_area(pt) * m.front_sign
    vis = np.nonzero(area > 1e-3)[0]
    if vis.size == 0:
        return None
    lo, hi = np.floor(uv.min(0)) - 1, np.ceil(uv.max(0)) + 2
    x0, y0 = int(max(lo[0], 0)), int(max(lo[1], 0))
    x1, y1 = int(min(hi[0], w)), int(min(hi[1], h))
    if x1 <= x0 or y1 <= y0:
        return None
    depth = vc[tri[vis], 2].mean(axis=1)
    order = vis[np.argsort(-depth, kind="stable")]  # painter's order: far first
    none = tri.shape[0]  # the id of "no triangle": the table's last row, all zeros
    ids = np.full((y1 - y0, x1 - x0), none, dtype=np.int32)
    roi_px = pt - np.array([x0, y0])
    fill = cv2.fillConvexPoly
    for poly, i in zip(_fixed(roi_px[order]), order.tolist(), strict=True):
        fill(ids, poly, i, cv2.LINE_8, _SHIFT)
    table = _texture_table(roi_px, m.tex_tri, m.normals_m @ rt.T)
    coef = np.take(table, ids, axis=0)  # (H, W, 7): each pixel's triangle's row
    xs = np.arange(x1 - x0, dtype=np.float32)[None, :]
    ys = np.arange(y1 - y0, dtype=np.float32)[:, None]
    mapx = coef[..., 0] * xs + coef[..., 1] * ys + coef[..., 2]
    mapy = coef[..., 3] * xs + coef[..., 4] * ys + coef[..., 5]
    tex = cv2.remap(m.texture, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lit = cv2.multiply(tex, cv2.merge([coef[..., 6]] * 3), dtype=cv2.CV_8U)
    alpha = (ids != none).view(np.uint8) * np.uint8(255)
    lit = cv2.bitwise_and(lit, lit, mask=alpha)
    whole = bool(lo[0] >= 0 and lo[1] >= 0 and hi[0] <= w and hi[1] <= h)
    return FaceSprite(x0, y0, np.dstack([lit, alpha]), uv, rt, whole)


def draw_head(
    frame: np.ndarray,
    r_head: np.ndarray,
    t_m: np.ndarray,
    k: np.ndarray,
    torso_m: np.ndarray | None,
) -> None:
    """Draw the body (if torso_m, the shoulders' top centre, metres) and the hair, in place."""
    m = face_model()
    rt = np.asarray(r_head, dtype=np.float64)
    t = np.asarray(t_m, dtype=np.float64)
    if torso_m is not None:
        neck_top = rt @ (FRONTAL @ _SKULL_CENTER_CM) / 100.0 + t
        draw_body(frame, neck_top, np.asarray(torso_m, dtype=np.float64), k, m.skin_bgr)
    skull = _project(m.skull_m @ rt.T + t, k)
    cv2.fillConvexPoly(frame, cv2.convexHull(_fixed(skull)), HAIR_BGR, cv2.LINE_AA, _SHIFT)


def draw_face(
    frame: np.ndarray,
    r_head: np.ndarray,
    t_m: np.ndarray,
    k: np.ndarray,
    torso_m: np.ndarray | None = None,
) -> float:
    """Draw body, hair and textured face into `frame` (BGR, in place); return visible fraction.

    r_head: head rotation (geometry.head_rotation), t_m: canonical-face origin in the camera
    frame (metres), k: 3x3 intrinsics in pixels, torso_m: the top centre of the shoulders in
    the camera frame (metres; None draws no body). The return value is the fraction of the 468
    vertices that project inside the image in front of the camera.
    """
    h, w = frame.shape[:2]
    draw_head(frame, r_head, t_m, k, torso_m)
    sprite = render_face(r_head, t_m, k, (h, w))
    if sprite is not None:
        sh, sw = sprite.bgra.shape[:2]
        over(frame[sprite.y0 : sprite.y0 + sh, sprite.x0 : sprite.x0 + sw], sprite.bgra)
    vc = face_points(r_head, t_m)
    uv = _project(vc, k)
    inside = (vc[:, 2] > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return float(inside.mean())


class FaceCache:
    """Draw a session's faces, re-rendering the mesh only when a warp of the last render is off.

    Between renders the last render (a FaceSprite) is laid down warped by the 2D affine map that
    best takes its vertices' pixels to the current pose's: a new render is made when any vertex
    would then be more than `tol_px` from its true pixel (depth parallax: the nose against the
    cheeks), when the head has turned more than `max_turn_deg` since (shading, which triangles
    show), or when the last render was cut by the frame's border. Body and hair are drawn every
    frame. So every face lies within tol_px of its exact render.
    """

    def __init__(self, tol_px: float = 0.5, max_turn_deg: float = 1.5) -> None:
        self.tol_px = tol_px
        self.cos_turn = float(np.cos(np.radians(max_turn_deg)))
        self.sprite: FaceSprite | None = None
        self._fit: tuple[np.ndarray, np.ndarray] | None = None  # the sprite's [uv 1], its pinv
        self.renders = 0  # mesh renders so far (the rest were warps)

    def _warp(self, uv: np.ndarray, r_head: np.ndarray) -> np.ndarray | None:
        """Return the 2x3 affine map last render -> now, or None if it is not close enough."""
        s = self.sprite
        if s is None or not s.whole:
            return None
        if (np.trace(s.r_head.T @ r_head) - 1.0) / 2.0 < self.cos_turn:
            return None
        if self._fit is None:  # least squares: a = pinv([uv 1]) @ uv_now, (3, 2)
            src = np.column_stack([s.uv, np.ones(len(s.uv))])
            self._fit = (src, np.linalg.pinv(src))
        src, pinv = self._fit
        a = pinv @ uv
        if np.abs(src @ a - uv).max() > self.tol_px:
            return None
        return np.asarray(a.T)

    def draw(
        self,
        frame: np.ndarray,
        r_head: np.ndarray,
        t_m: np.ndarray,
        k: np.ndarray,
        torso_m: np.ndarray | None = None,
    ) -> None:
        """Draw body, hair and the face at this pose into frame (in place)."""
        h, w = frame.shape[:2]
        rt = np.asarray(r_head, dtype=np.float64)
        draw_head(frame, rt, t_m, k, torso_m)
        uv = _project(face_points(rt, t_m), k)
        a = self._warp(uv, rt)
        if a is None:
            self.sprite, self._fit = render_face(rt, t_m, k, (h, w)), None
            self.renders += 1
            a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        s = self.sprite
        if s is None:
            return
        sh, sw = s.bgra.shape[:2]
        corners = np.array([[0, 0], [sw, 0], [0, sh], [sw, sh]], dtype=np.float64)
        corners += np.array([s.x0, s.y0], dtype=np.float64)
        moved = corners @ a[:, :2].T + a[:, 2]
        lo, hi = np.floor(moved.min(0)).astype(int), np.ceil(moved.max(0)).astype(int) + 1
        x0, y0, x1, y1 = max(lo[0], 0), max(lo[1], 0), min(hi[0], w), min(hi[1], h)
        if x1 <= x0 or y1 <= y0:
            return
        m = a.copy()  # sprite pixel -> destination patch pixel
        m[:, 2] = a[:, :2] @ (s.x0, s.y0) + a[:, 2] - (x0, y0)
        patch = cv2.warpAffine(
            s.bgra, m, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )
        over(frame[y0:y1, x0:x1], patch)


def main() -> int:
    """Measure the texture landmarks and write stages/sim/astronaut_landmarks.csv."""
    pts = measure_texture_landmarks()
    header = (
        "FaceMesh V2 landmarks 0..467 on skimage.data.astronaut() (x, y pixels), measured by\n"
        "stages.sim.face.measure_texture_landmarks (python -m stages.sim.face)"
    )
    np.savetxt(LANDMARK_CSV, pts, fmt="%.3f", delimiter=",", header=header)
    print(f"wrote {LANDMARK_CSV}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
