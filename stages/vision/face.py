"""Face landmarks (MediaPipe FaceMesh V2), BlazeFace re-detection, head pose by PnP.

Both TFLite models run on OpenVINO (`openvino`), LiteRT (`ai-edge-litert`) or cv2.dnn
(`runtime`: see RUNTIMES). OpenVINO (through oneDNN's ISA cap) and cv2.dnn (through OpenCV's) run
at the pinned CPU level of stages.cpu; LiteRT cannot be pinned, so `auto` skips it while the pins
are on.
Images are BGR uint8 arrays; landmark coordinates are image pixels (x right, y down). Head pose
follows stages.core.geometry: R = Rz(roll) Ry(yaw) Rx(pitch) in the camera optical frame.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stages import cpu
from stages.core import assets, geometry
from stages.core.errors import ParamsError
from stages.vision import lens

LANDMARK_SIZE = 256  # FaceMesh V2 input, pixels
DETECTOR_SIZE = 192  # BlazeFace full-range input, pixels
N_MESH = 468  # mesh landmarks (the model also gives 10 iris points, unused)
EYE_RIGHT, EYE_LEFT = 33, 263  # outer eye corners: the subject's right eye is on the image left


@dataclass(frozen=True)
class Roi:
    """A square, rotated crop: centre and side in pixels, angle in radians (image x toward y)."""

    cx: float
    cy: float
    size: float
    angle: float

    def crop_to_image(self, n: int) -> np.ndarray:
        """Return the 2x3 affine mapping crop pixels (n x n) to image pixels."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        k = self.size / n
        a = np.array([[c * k, -s * k], [s * k, c * k]])
        centre = np.array([self.cx, self.cy]) - a @ np.array([n / 2.0, n / 2.0])
        return np.hstack([a, centre[:, None]])


@dataclass(frozen=True)
class Detection:
    """A BlazeFace detection: box (x0, y0, x1, y1) and 6 keypoints (6, 2), image pixels."""

    box: np.ndarray
    keypoints: np.ndarray
    score: float


@dataclass(frozen=True)
class HeadPose:
    """Head angles in degrees, model pose (R_cam_model, t in cm), mean reprojection error in px."""

    roll: float
    pitch: float
    yaw: float
    r_cam_model: np.ndarray  # (3, 3): canonical face frame -> camera optical frame
    t_cm: np.ndarray  # (3,) face model origin in the camera frame, centimetres
    reproj_err_px: float


@cache
def _anchors() -> np.ndarray:
    """Return the full-range BlazeFace anchor centres (2304, 2), normalised, on a 48 x 48 grid."""
    n = DETECTOR_SIZE // 4  # one layer, stride 4, one anchor per cell, fixed anchor size 1
    ys, xs = np.mgrid[0:n, 0:n]
    return np.stack([(xs.ravel() + 0.5) / n, (ys.ravel() + 0.5) / n], axis=1)


# auto: the fastest installed runtime whose landmarks agree (stages/bench/vision.py measures all
# three on the same crops): OpenVINO, then LiteRT, then cv2.dnn
RUNTIMES = ("auto", "cv2", "litert", "openvino")
LITERT_PIN = "ai-edge-litert==2.3.0"
OPENVINO_PIN = "openvino==2026.5.1"
_PINS = {"litert": LITERT_PIN, "openvino": OPENVINO_PIN}  # the runtimes that need a package


def litert_installed() -> bool:
    """Return whether LiteRT (the `ai_edge_litert` package) can be imported."""
    return importlib.util.find_spec("ai_edge_litert") is not None


def openvino_installed() -> bool:
    """Return whether OpenVINO (the `openvino` package) can be imported."""
    return importlib.util.find_spec("openvino") is not None


def runtime_installed(runtime: str) -> bool:
    """Return whether a runtime of _PINS ("litert", "openvino") can be imported."""
    return {"litert": litert_installed, "openvino": openvino_installed}[runtime]()


def resolve_runtime(runtime: str, *, key: str = "head_pose.runtime") -> str:
    """Return "cv2", "litert" or "openvino" for a RUNTIMES name; ParamsError if it cannot run."""
    if runtime not in RUNTIMES:
        raise ParamsError(f"{key} must be one of {', '.join(RUNTIMES)}, got {runtime!r}")
    if runtime == "auto":
        # LiteRT's kernels (XNNPACK) pick AVX-512 or AVX2 by CPU with no switch to pin them:
        # with the CPU pins on (stages.cpu) auto takes the runtimes that have one
        order = ("openvino", "litert") if not cpu.enabled() else ("openvino",)
        return next((rt for rt in order if runtime_installed(rt)), "cv2")
    if runtime in _PINS and not runtime_installed(runtime):
        pin = _PINS[runtime]
        raise ParamsError(
            f"{key} is {runtime} but {pin.split('==')[0]} is not installed "
            f"(pip install -c requirements.lock {pin}, or set {key}: cv2)"
        )
    return runtime


@contextmanager
def _stderr_to_devnull() -> Iterator[None]:
    """Point file descriptor 2 at /dev/null for the block (output of C code included)."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


class Model:
    """One TFLite model on one runtime: an RGB uint8 image in, {output name: array} out."""

    def __init__(self, blob: bytes, runtime: str, batch: int = 1) -> None:
        self.runtime = resolve_runtime(runtime)
        self.batch = max(1, int(batch))  # images one `many` call sends together (OpenVINO)
        self._blob = blob
        self._batched: tuple[Any, Any, list[tuple[str, int]]] | None = None  # made on first use
        if self.runtime == "openvino":
            self._req, self._ov_in, self._ov_outs = _openvino_request(blob)
        elif self.runtime == "litert":
            from ai_edge_litert.interpreter import Interpreter

            with _stderr_to_devnull():  # LiteRT logs "INFO: Created ... XNNPACK delegate" in C
                self._itp = Interpreter(model_content=blob, num_threads=1)  # one core per worker
                self._itp.allocate_tensors()
            self._in = self._itp.get_input_details()[0]["index"]
            self._outs = [(d["name"], d["index"]) for d in self._itp.get_output_details()]
        else:
            self._net = cv2.dnn.readNetFromTFLite(np.frombuffer(blob, dtype=np.uint8))
            self._net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)
            self._names = list(self._net.getUnconnectedOutLayersNames())

    def __call__(self, rgb: np.ndarray, scale: float, offset: float = 0.0) -> dict[str, np.ndarray]:
        """Run on rgb (H, W, 3) uint8 fed as float32 rgb / scale - offset; outputs by name."""
        if self.runtime == "openvino":
            _fill_input(self._ov_in.data[0], rgb, scale, offset)  # the request's own buffer
            self._req.infer()
            return {name: self._req.get_output_tensor(i).data.copy() for name, i in self._ov_outs}
        if self.runtime == "litert":
            # LiteRT's own input buffer (no extra copy); the view is gone before invoke, as
            # LiteRT refuses to run while a view of its buffers is alive
            _fill_input(self._itp.tensor(self._in)()[0], rgb, scale, offset)
            self._itp.invoke()
            return {name: self._itp.get_tensor(i) for name, i in self._outs}
        blob = rgb.astype(np.float32) / scale  # the same float32 values as above
        if offset:
            blob = blob - offset
        self._net.setInput(blob.transpose(2, 0, 1)[None])  # cv2.dnn takes NCHW
        return dict(zip(self._names, self._net.forward(self._names), strict=True))

    def many(
        self, rgbs: list[np.ndarray], scale: float, offset: float = 0.0
    ) -> list[dict[str, np.ndarray]]:
        """Run on each image of rgbs as __call__ does; OpenVINO sends up to `batch` at once.

        A batch's outputs are the same bytes as one image at a time (each image's outputs depend
        on its own input only; tests/vision/test_face_batch.py checks it), so batching changes
        only the speed: the model's weights are read once for `batch` images. A slot a short
        batch leaves unused keeps an earlier input; its outputs are not read.
        """
        if self.runtime != "openvino" or self.batch == 1 or len(rgbs) <= 1:
            return [self(x, scale, offset) for x in rgbs]
        if self._batched is None:
            self._batched = _openvino_request(self._blob, self.batch)
        req, tensor, outs = self._batched
        res: list[dict[str, np.ndarray]] = []
        for a in range(0, len(rgbs), self.batch):
            part = rgbs[a : a + self.batch]
            x = tensor.data
            for b, rgb in enumerate(part):
                _fill_input(x[b], rgb, scale, offset)
            req.infer()
            got = [(name, req.get_output_tensor(i).data) for name, i in outs]
            res.extend({name: v[b : b + 1].copy() for name, v in got} for b in range(len(part)))
        return res


def _fill_input(x: np.ndarray, rgb: np.ndarray, scale: float, offset: float) -> None:
    """Write rgb / scale - offset into a runtime's float32 input buffer x, in place."""
    np.divide(rgb, np.float32(scale), out=x, dtype=np.float32)
    if offset:
        np.subtract(x, np.float32(offset), out=x)


@cache
def _openvino_core() -> Any:
    """Return the process's one OpenVINO Core: every model is compiled on it.

    Why one: each Core loads its own CPU plugin, and the plugin (OpenVINO 2026.5) installs a
    signal stack (sigaltstack) for its thread; on destruction it unmaps that stack and puts
    back the one it replaced, even when that one, another plugin's, is unmapped already. Once
    the face models were freed other than newest first (as head pose leaves them), the main
    thread's signal stack was unmapped memory; Python's handlers run on it (SA_ONSTACK), so the
    kernel could not deliver the next SIGTERM or SIGINT and killed the process with SIGSEGV
    wherever it was (issue 27, case 15). One plugin, kept for the process: one stack, mapped.
    """
    import openvino as ov

    return ov.Core()


def _openvino_request(blob: bytes, batch: int = 1) -> tuple[Any, Any, list[tuple[str, int]]]:
    """Compile a TFLite model on OpenVINO's CPU plugin: one thread, float32, `batch` images.

    Returns (infer request, its input tensor, [(output name, output index)]). OpenVINO reads
    TFLite from a file only, so the blob goes through a temporary file.
    """
    core = _openvino_core()
    with tempfile.TemporaryDirectory(prefix="reachcast-ov-") as tmp:
        path = Path(tmp) / "model.tflite"
        path.write_bytes(blob)
        model = core.read_model(str(path))
        shape = model.inputs[0].get_partial_shape()
        if shape[0].is_dynamic or batch != 1:  # a fixed batch: 1.3x a dynamic one at 1
            model.reshape([batch, *(d.get_length() for d in list(shape)[1:])])
        compiled = core.compile_model(
            model,
            "CPU",
            {
                "INFERENCE_NUM_THREADS": 1,  # one core per worker, as LiteRT
                "NUM_STREAMS": 1,
                "INFERENCE_PRECISION_HINT": "f32",  # never bf16/f16 where the CPU has them
                "PERFORMANCE_HINT": "LATENCY",
                "ENABLE_CPU_PINNING": False,  # the workers share the machine's cores
            },
        )
    req = compiled.create_infer_request()
    outs = [(o.get_any_name(), i) for i, o in enumerate(compiled.outputs)]
    return req, req.get_input_tensor(), outs


def _nms(boxes: np.ndarray, scores: np.ndarray, iou_thr: float) -> list[int]:
    """Return kept indices by greedy non-maximum suppression (highest score first)."""
    order = np.argsort(-scores, kind="stable")
    keep: list[int] = []
    areas = (boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])
    while order.size:
        i = int(order[0])
        keep.append(i)
        rest = order[1:]
        x0 = np.maximum(boxes[i, 0], boxes[rest, 0])
        y0 = np.maximum(boxes[i, 1], boxes[rest, 1])
        x1 = np.minimum(boxes[i, 2], boxes[rest, 2])
        y1 = np.minimum(boxes[i, 3], boxes[rest, 3])
        inter = np.clip(x1 - x0, 0, None) * np.clip(y1 - y0, 0, None)
        iou = inter / np.maximum(areas[i] + areas[rest] - inter, 1e-12)
        order = rest[iou <= iou_thr]
    return keep


def _map_detection(det: Detection, m: np.ndarray) -> Detection:
    """Return a detection moved by the 2x3 affine m (box: bounding box of its mapped corners)."""
    x0, y0, x1, y1 = det.box
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) @ m[:, :2].T + m[:, 2]
    side = float(max(x1 - x0, y1 - y0))
    c = corners.mean(axis=0)
    box = np.array([c[0] - side / 2, c[1] - side / 2, c[0] + side / 2, c[1] + side / 2])
    return Detection(box, det.keypoints @ m[:, :2].T + m[:, 2], det.score)


class FaceTracker:
    """Per-stream face landmark tracker: the previous landmarks give the next crop.

    One instance per worker process (models are not shared); call reset() between streams.
    `runtime`: RUNTIMES name for both models (auto: LiteRT when installed, else cv2.dnn).
    """

    def __init__(
        self,
        *,
        track_score: float = 0.5,
        detect_score: float = 0.6,
        nms_iou: float = 0.3,
        roi_scale: float = 1.5,
        refine_passes: int = 4,
        detect_angles: tuple[float, ...] = (0.0, 45.0, -45.0, 90.0, -90.0),
        runtime: str = "auto",
        batch: int = 1,
    ) -> None:
        self.track_score = track_score
        self.detect_score = detect_score
        self.nms_iou = nms_iou
        self.roi_scale = roi_scale
        self.refine_passes = refine_passes
        self.detect_angles = detect_angles
        self.runtime = resolve_runtime(runtime)
        self._mesh = Model(
            assets.task_member("face_landmarks_detector.tflite"), self.runtime, batch=batch
        )
        self._det = Model(assets.path(assets.FACE_DETECTOR_FULL_RANGE).read_bytes(), self.runtime)
        self._roi: Roi | None = None

    def reset(self) -> None:
        """Forget the tracked face (the next frame runs the detector)."""
        self._roi = None

    @property
    def roi(self) -> Roi | None:
        """The crop the next frame is tracked in; None: the next frame runs the detector."""
        return self._roi

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Return BlazeFace detections, best first, in image px; tilted faces via rotated copies."""
        h, w = image.shape[:2]
        for deg in self.detect_angles:
            if deg == 0.0:
                found = self._detect_upright(image)
                if found:
                    return found
                continue
            m = cv2.getRotationMatrix2D((w / 2.0, h / 2.0), deg, 1.0)  # image -> rotated copy
            rot = cv2.warpAffine(image, m, (w, h), flags=cv2.INTER_LINEAR)
            found = self._detect_upright(rot)
            if found:
                inv = cv2.invertAffineTransform(m)
                return [_map_detection(d, inv) for d in found]
        return []

    def _detect_upright(self, image: np.ndarray) -> list[Detection]:
        """Return full-range BlazeFace detections of one image, best first, in image pixels."""
        h, w = image.shape[:2]
        side = max(h, w)  # letterbox to a square, keeping the aspect ratio
        pad = np.zeros((side, side, 3), dtype=np.uint8)
        oy, ox = (side - h) // 2, (side - w) // 2
        pad[oy : oy + h, ox : ox + w] = image
        x = cv2.resize(pad, (DETECTOR_SIZE, DETECTOR_SIZE), interpolation=cv2.INTER_AREA)
        outs = self._det(cv2.cvtColor(x, cv2.COLOR_BGR2RGB), 127.5, 1.0)  # to [-1, 1]
        reg = next(v for k, v in outs.items() if "regressor" in k).reshape(-1, 16)
        cls = next(v for k, v in outs.items() if "classifier" in k).reshape(-1)
        scores = 1.0 / (1.0 + np.exp(-np.clip(cls, -100.0, 100.0)))
        idx = np.flatnonzero(scores >= self.detect_score)
        if idx.size == 0:
            return []
        anc = _anchors()[idx]
        r = reg[idx] / DETECTOR_SIZE
        cxy = r[:, 0:2] + anc
        half = r[:, 2:4] / 2.0
        boxes = np.hstack([cxy - half, cxy + half]) * side - np.array([ox, oy, ox, oy])
        kps = (r[:, 4:16].reshape(-1, 6, 2) + anc[:, None, :]) * side - np.array([ox, oy])
        keep = _nms(boxes, scores[idx], self.nms_iou)
        return [Detection(boxes[i], kps[i], float(scores[idx][i])) for i in keep]

    def _roi_from_detection(self, det: Detection) -> Roi:
        eye_r, eye_l = det.keypoints[0], det.keypoints[1]
        angle = float(np.arctan2(eye_l[1] - eye_r[1], eye_l[0] - eye_r[0]))
        cx, cy = (det.box[0] + det.box[2]) / 2.0, (det.box[1] + det.box[3]) / 2.0
        size = max(det.box[2] - det.box[0], det.box[3] - det.box[1]) * self.roi_scale
        return Roi(float(cx), float(cy), float(size), angle)

    def _roi_from_landmarks(self, lm: np.ndarray) -> Roi:
        d = lm[EYE_LEFT, :2] - lm[EYE_RIGHT, :2]
        angle = float(np.arctan2(d[1], d[0]))
        c, s = np.cos(angle), np.sin(angle)
        rot = np.array([[c, s], [-s, c]])  # image -> face-aligned axes
        q = lm[:N_MESH, :2] @ rot.T
        lo, hi = q.min(axis=0), q.max(axis=0)
        centre = rot.T @ ((lo + hi) / 2.0)
        size = float(np.max(hi - lo)) * self.roi_scale
        return Roi(float(centre[0]), float(centre[1]), size, angle)

    def landmarks_in(self, image: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
        """Return (landmarks (478, 3): x, y image px and relative depth, face score 0..1) in roi."""
        m, rgb = _crop(image, roi)
        return _read_mesh(self._mesh(rgb, 255.0), m, roi)  # to [0, 1]

    def landmarks_many(
        self, images: list[np.ndarray], rois: list[Roi]
    ) -> list[tuple[np.ndarray, float]]:
        """landmarks_in of each (image, roi) pair, the model's runs batched: the same values."""
        crops = [_crop(img, roi) for img, roi in zip(images, rois, strict=True)]
        outs = self._mesh.many([rgb for _m, rgb in crops], 255.0)
        return [
            _read_mesh(o, m, roi) for o, (m, _rgb), roi in zip(outs, crops, rois, strict=True)
        ]

    def step_many(
        self, images: list[np.ndarray], rois: list[Roi | None]
    ) -> tuple[list[tuple[np.ndarray | None, float, bool]], list[Roi | None]]:
        """step() for several independent streams at once: one frame of each, with its crop.

        rois[i] is stream i's tracked crop (None: it re-detects). Returns step()'s result for
        each stream and each stream's next crop. The tracked streams' landmarks run as one batch;
        a stream that lost its face re-detects alone, as step() does. The results are step()'s.
        """
        results: list[tuple[np.ndarray | None, float, bool] | None] = [None] * len(images)
        nxt = list(rois)
        tracked = [(i, roi) for i, roi in enumerate(rois) if roi is not None]
        got = self.landmarks_many([images[i] for i, _ in tracked], [roi for _, roi in tracked])
        for (i, _roi), (lm, score) in zip(tracked, got, strict=True):
            if score >= self.track_score:
                nxt[i] = self._roi_from_landmarks(lm)
                results[i] = (lm[:N_MESH], score, False)
        for i, res in enumerate(results):
            if res is None:  # lost or never tracked: the detector, as step() runs it
                self._roi = None
                results[i] = self.step(images[i])
                nxt[i] = self._roi
        self._roi = None
        return [r for r in results if r is not None], nxt

    def step(self, image: np.ndarray) -> tuple[np.ndarray | None, float, bool]:
        """Track one frame: return (mesh landmarks (468, 3) px or None, face score, re-detected)."""
        if self._roi is not None:
            lm, score = self.landmarks_in(image, self._roi)
            if score >= self.track_score:
                self._roi = self._roi_from_landmarks(lm)
                return lm[:N_MESH], score, False
        self._roi = None
        dets = self.detect(image)
        if not dets:
            return None, 0.0, True
        lm, score = self.landmarks_in(image, self._roi_from_detection(dets[0]))
        # detector keypoints give only a rough crop (worst for turned faces): re-crop on the
        # landmarks until the crop settles, so a re-detected frame sees what tracking would see
        roi = self._roi_from_landmarks(lm)
        for _ in range(self.refine_passes):
            lm2, score2 = self.landmarks_in(image, roi)
            new = self._roi_from_landmarks(lm2)
            settled = abs(new.angle - roi.angle) < np.deg2rad(0.2)
            if score2 < self.track_score and score >= self.track_score:
                break  # the re-crop lost a face the detector crop had
            lm, score, roi = lm2, score2, new
            if settled and score >= self.track_score:
                break
        if score < self.track_score:
            return None, score, True
        self._roi = roi
        return lm[:N_MESH], score, True


def _crop(image: np.ndarray, roi: Roi) -> tuple[np.ndarray, np.ndarray]:
    """Return (2x3 map crop px -> image px, the roi's RGB crop (256, 256, 3) for the mesh model)."""
    m = roi.crop_to_image(LANDMARK_SIZE)
    crop = cv2.warpAffine(
        image,
        m,
        (LANDMARK_SIZE, LANDMARK_SIZE),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_CONSTANT,
    )
    return m, cv2.cvtColor(crop, cv2.COLOR_BGR2RGB)


def _read_mesh(outs: dict[str, np.ndarray], m: np.ndarray, roi: Roi) -> tuple[np.ndarray, float]:
    """Return (landmarks (478, 3) in image px, face score) from the mesh model's outputs."""
    lm = outs["Identity"].reshape(478, 3).astype(np.float64)  # crop pixels
    logit = float(outs["Identity_1"].ravel()[0])  # face presence (Identity_2: tongue)
    score = 1.0 / (1.0 + np.exp(-min(max(logit, -100.0), 100.0)))  # np.clip: ~10 us a call
    xy = lm[:, :2] @ m[:, :2].T + m[:, 2]
    z = lm[:, 2] * roi.size / LANDMARK_SIZE
    return np.column_stack([xy, z]), float(score)


@cache
def _shared_tracker() -> FaceTracker:
    return FaceTracker()


def landmarks(image_bgr: np.ndarray) -> np.ndarray | None:
    """Return the 468 mesh landmarks (x, y px, relative depth px) of the best face, or None."""
    tracker = _shared_tracker()
    tracker.reset()
    lm, _, _ = tracker.step(image_bgr)
    tracker.reset()
    return lm


def solve_head_pose(
    lm_px: np.ndarray, k: np.ndarray, dist: lens.Distortion | None = None
) -> HeadPose | None:
    """Fit the canonical face to landmarks (468, 2+) px: SQPnP, then LM; None if PnP fails."""
    obj = assets.canonical_face().vertices  # (468, 3) cm
    img = np.ascontiguousarray(lm_px[:N_MESH, :2], dtype=np.float64)
    img, d = lens.for_pnp(img, k, dist)  # fisheye: undistorted points, zero distortion
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=cv2.SOLVEPNP_SQPNP)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    err = float(np.mean(np.linalg.norm(proj.reshape(-1, 2) - img, axis=1)))
    r_cam_model, _ = cv2.Rodrigues(rvec)
    roll, pitch, yaw = geometry.head_angles(r_cam_model @ geometry.FRONTAL.T)
    return HeadPose(roll, pitch, yaw, r_cam_model, tvec.ravel(), err)
