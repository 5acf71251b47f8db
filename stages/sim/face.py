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
    )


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
    m = face_model()
    h, w = frame.shape[:2]
    rt = np.asarray(r_head, dtype=np.float64)
    t = np.asarray(t_m, dtype=np.float64)
    vc = m.vertices_m @ rt.T + t  # (468, 3) camera frame
    uv = _project(vc, k)
    inside = (vc[:, 2] > 0.05) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    if torso_m is not None:
        neck_top = (rt @ (FRONTAL @ _SKULL_CENTER_CM) / 100.0 + t)[None]
        draw_body(frame, neck_top[0], np.asarray(torso_m, dtype=np.float64), k, m.skin_bgr)
    skull = _project(m.skull_m @ rt.T + t, k)
    hull = cv2.convexHull(_fixed(skull))
    cv2.fillConvexPoly(frame, hull, HAIR_BGR, cv2.LINE_AA, _SHIFT)

    tri = m.triangles
    pt = uv[tri]  # (T, 3, 2)
    area = _signed_area(pt) * m.front_sign
    vis = np.nonzero(area > 1e-3)[0]
    if vis.size == 0:
        return float(inside.mean())
    x0 = int(max(np.floor(uv[:, 0].min()) - 1, 0))
    y0 = int(max(np.floor(uv[:, 1].min()) - 1, 0))
    x1 = int(min(np.ceil(uv[:, 0].max()) + 2, w))
    y1 = int(min(np.ceil(uv[:, 1].max()) + 2, h))
    if x1 <= x0 or y1 <= y0:
        return float(inside.mean())
    depth = vc[tri[vis], 2].mean(axis=1)
    order = vis[np.argsort(-depth, kind="stable")]  # painter's order: far first
    ids = np.full((y1 - y0, x1 - x0), -1, dtype=np.int32)
    local = _fixed(pt - np.array([x0, y0]))
    for i in order.tolist():
        cv2.fillConvexPoly(ids, local[i], i, cv2.LINE_8, _SHIFT)
    # per-triangle affine map ROI pixel (x, y, 1) -> photo pixel, and a Lambert shade factor
    src = np.concatenate([pt[order] - np.array([x0, y0]), np.ones((order.size, 3, 1))], axis=2)
    dst = m.tex_xy[tri[order]]  # (n, 3, 2)
    table = np.zeros((tri.shape[0], 7), dtype=np.float32)
    table[order, :6] = np.transpose(np.linalg.solve(src, dst), (0, 2, 1)).reshape(-1, 6)
    e1 = vc[tri[order, 1]] - vc[tri[order, 0]]
    e2 = vc[tri[order, 2]] - vc[tri[order, 0]]
    nrm = np.cross(e1, e2)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True) + 1e-12
    nrm *= -np.sign(nrm[:, 2:3] + 1e-12)  # toward the camera
    light = np.array([-0.35, -0.45, -0.82])  # from above-left of the camera
    table[order, 6] = 0.72 + 0.33 * np.clip(nrm @ light, 0.0, 1.0)
    coef = table[np.maximum(ids, 0)]  # (H, W, 7)
    xs = np.arange(x1 - x0, dtype=np.float32)[None, :]
    ys = np.arange(y1 - y0, dtype=np.float32)[:, None]
    mapx = coef[..., 0] * xs + coef[..., 1] * ys + coef[..., 2]
    mapy = coef[..., 3] * xs + coef[..., 4] * ys + coef[..., 5]
    tex = cv2.remap(m.texture, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lit = (tex * coef[..., 6:7]).clip(0, 255).astype(np.uint8)
    np.copyto(frame[y0:y1, x0:x1], lit, where=(ids >= 0)[..., None])
    return float(inside.mean())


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
