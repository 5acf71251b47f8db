"""Frame transforms: chain /tf_static and /tf between two frames, once or at each frame time.

A transform is the pose of its child frame in its parent frame (metres, quaternion x, y, z, w);
chains run through intermediate frames in either direction (base_link -> table -> camera_mount ->
camera_optical, or any of those published the other way round). Between two frames the latest
published transform holds, whichever way it points.

Loops: the search visits each frame once, so a loop cannot hang it. A loop whose transforms agree
(a direct base -> camera beside the chain through the mount) is redundant and accepted; one whose
transforms disagree by more than LOOP_TOL_M or LOOP_TOL_DEG means two calibrations were published
for the same frames, and which is right cannot be known: that is an error naming the loop's edge.

/tf: a pair of frames takes, at time t, its latest /tf transform stamped at or before t (integer
ns), else its static one; a frame before the first /tf transform of its chain has no pose.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from stages.core import geometry
from stages.core.errors import RecordingError
from stages.io.records import TFMessage, Transform

LOOP_TOL_M = 1e-3  # two chains to one frame may differ by this much translation, metres
LOOP_TOL_DEG = 0.1  # and this much rotation, degrees
SOURCES = ("tf_static", "tf", "params")  # where a camera pose may come from, in order of preference

_Key = tuple[str, str]  # an unordered frame pair, sorted


class TransformError(ValueError):
    """A transform chain cannot be built."""

    word = "unusable"  # how the chain is described in the stage's error line


class NotFiniteError(TransformError):
    """A transform on the chain has a zero-norm quaternion or a NaN/inf value."""

    word = "not finite"


class LoopError(TransformError):
    """The transforms form a loop whose chains disagree."""

    word = "ambiguous"


@dataclass(frozen=True)
class Extrinsics:
    """params `<stage>.extrinsics`: the pose of camera_frame in base_frame."""

    translation: tuple[float, ...]  # [x, y, z] metres
    rotation_xyzw: tuple[float, ...]  # [x, y, z, w], normalised on use

    def matrix(self) -> np.ndarray:
        """Return T_base_camera (4x4, metres), or raise TransformError."""
        if len(self.translation) != 3 or len(self.rotation_xyzw) != 4:
            raise TransformError(
                "extrinsics need translation: [x, y, z] and rotation_xyzw: [x, y, z, w]"
            )
        return to_matrix(self.translation, self.rotation_xyzw, "extrinsics")


def to_matrix(
    translation: Iterable[float], rotation_xyzw: Iterable[float], what: str
) -> np.ndarray:
    """Return the 4x4 transform of a translation (m) and quaternion (x, y, z, w), or raise."""
    t = np.asarray(tuple(translation), dtype=np.float64)
    q = np.asarray(tuple(rotation_xyzw), dtype=np.float64)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
        raise NotFiniteError(f"{what} has NaN or inf (translation {t.tolist()}, q {q.tolist()})")
    if np.linalg.norm(q) < 1e-9:
        raise NotFiniteError(f"{what} has a quaternion of zero norm {q.tolist()}")
    return geometry.transform(geometry.quat_to_matrix(q), t)


def _matrix(tr: Transform) -> np.ndarray:
    return to_matrix(tr.translation, tr.rotation, f"transform {tr.parent} -> {tr.child}")


def _key(tr: Transform) -> _Key:
    a, b = sorted((tr.parent, tr.child))
    return a, b


def _latest(transforms: Iterable[Transform]) -> dict[_Key, Transform]:
    """Return {frame pair: latest transform}; a frame's transform to itself is passed over."""
    out: dict[_Key, Transform] = {}
    for tr in transforms:
        if tr.parent != tr.child:
            out[_key(tr)] = tr
    return out


def _chain(edges: dict[_Key, Transform], parent: str, child: str) -> np.ndarray | None:
    """Return T_parent_child through `edges` (breadth first: fewest hops), or None."""
    if parent == child:
        return np.eye(4)
    adjacent: dict[str, list[Transform]] = {}
    for tr in edges.values():
        adjacent.setdefault(tr.parent, []).append(tr)
        adjacent.setdefault(tr.child, []).append(tr)
    if parent not in adjacent or child not in adjacent:
        return None
    pose: dict[str, np.ndarray] = {parent: np.eye(4)}
    bad: dict[str, TransformError] = {}  # frame -> the bad transform on its chain
    tree: set[_Key] = set()
    todo = deque([parent])
    while todo:
        f = todo.popleft()
        for tr in adjacent[f]:
            nxt = tr.child if tr.parent == f else tr.parent
            if nxt in pose:
                continue
            tree.add(_key(tr))
            try:
                m = _matrix(tr)
            except TransformError as err:
                bad[nxt], m = err, np.full((4, 4), np.nan)
            else:
                if f in bad:
                    bad[nxt] = bad[f]
            pose[nxt] = pose[f] @ (m if tr.parent == f else np.linalg.inv(m))
            todo.append(nxt)
    if child not in pose:
        return None
    if child in bad:
        raise bad[child]
    _check_loops(edges, tree, pose, bad)
    return pose[child]


def _check_loops(
    edges: dict[_Key, Transform],
    tree: set[_Key],
    pose: dict[str, np.ndarray],
    bad: dict[str, TransformError],
) -> None:
    """Raise LoopError when a transform outside the search tree disagrees with the tree."""
    for key, tr in edges.items():
        if key in tree or tr.parent not in pose or tr.parent in bad or tr.child in bad:
            continue
        try:
            m = _matrix(tr)
        except TransformError:
            continue  # not on any chain used
        via = pose[tr.parent] @ m
        d = np.linalg.inv(pose[tr.child]) @ via
        dist = float(np.linalg.norm(d[:3, 3]))
        ang = float(np.degrees(np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1.0, 1.0))))
        if dist > LOOP_TOL_M or ang > LOOP_TOL_DEG:
            raise LoopError(
                f"the transforms form a loop that disagrees: {tr.parent} -> {tr.child} differs "
                f"from the chain through the other frames by {dist * 1000:.1f} mm and {ang:.2f} deg"
            )


def frame_pose(transforms: Iterable[Transform], parent: str, child: str) -> np.ndarray | None:
    """Return T_parent_child (4x4, metres) by chaining transforms either way, or None."""
    return _chain(_latest(transforms), parent, child)


def frames_of(transforms: Iterable[Transform]) -> list[str]:
    """Return the sorted frame names the transforms mention."""
    return sorted({f for tr in transforms for f in (tr.parent, tr.child)})


class _Series:
    """One frame pair's /tf transforms, stored compactly (a repeated value is kept once)."""

    __slots__ = ("stamps", "values")

    def __init__(self) -> None:
        self.stamps: list[int] = []  # ns, in arrival order
        self.values: list[tuple[Any, ...]] = []  # (forward, tx, ty, tz, qx, qy, qz, qw)

    def add(self, t: int, value: tuple[Any, ...]) -> None:
        if self.values and self.values[-1] == value and t >= self.stamps[-1]:
            return  # the same pose again (a static camera on /tf): it already holds
        self.stamps.append(t)
        self.values.append(value)


class TfBuffer:
    """Static transforms plus /tf transforms over time; look chains up at integer ns times."""

    def __init__(self, static: Iterable[Transform] = ()) -> None:
        self.static = _latest(static)
        self._dynamic: dict[_Key, _Series] = {}
        self._n = 0

    def add(self, transforms: Iterable[Transform], stamps: Iterable[int] | None = None) -> None:
        """Add /tf transforms, each holding from its stamp (ns; default its header stamp)."""
        trs = list(transforms)
        ts = [tr.stamp for tr in trs] if stamps is None else list(stamps)
        for tr, t in zip(trs, ts, strict=True):
            if tr.parent == tr.child:
                continue
            key = _key(tr)
            value = (tr.parent == key[0], *tr.translation, *tr.rotation)
            self._dynamic.setdefault(key, _Series()).add(int(t), value)
            self._n += 1

    def __len__(self) -> int:
        return self._n

    def frames(self) -> list[str]:
        """Return the sorted frame names, static and dynamic."""
        return sorted({f for k in (*self.static, *self._dynamic) for f in k})

    def _relevant(self, parent: str, child: str) -> list[_Key]:
        """Return the /tf pairs that can change the chain parent -> child.

        When the frames connected to `parent` form a tree (tf's usual shape), only the pairs on
        its one path to `child` matter; with a loop, every pair of the component does.
        """
        adjacent: dict[str, set[str]] = {}
        for a, b in (*self.static, *self._dynamic):
            adjacent.setdefault(a, set()).add(b)
            adjacent.setdefault(b, set()).add(a)
        prev: dict[str, str | None] = {parent: None}
        todo = deque([parent])
        while todo:
            f = todo.popleft()
            for nxt in sorted(adjacent.get(f, ())):
                if nxt not in prev:
                    prev[nxt] = f
                    todo.append(nxt)
        if child not in prev:
            return []
        n_edges = sum(len(adjacent[f]) for f in prev) // 2
        if n_edges > len(prev) - 1:  # a loop: every pair of the component
            return sorted(k for k in self._dynamic if k[0] in prev)
        path, f = [], child
        while (up := prev[f]) is not None:
            path.append(tuple(sorted((f, up))))
            f = up
        return sorted(k for k in path if k in self._dynamic)

    def track(self, parent: str, child: str, t_ns: np.ndarray) -> np.ndarray:
        """Return T_parent_child at each time (N, 4, 4); NaN where no chain holds yet."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        out = np.full((t_ns.size, 4, 4), np.nan)
        keys = self._relevant(parent, child)
        series = [self._dynamic[k] for k in keys]
        orders = [np.argsort(np.array(s.stamps, dtype=np.int64), kind="stable") for s in series]
        # (N, E): which sample of each pair holds at each time (position in stamp order), -1: none
        idx = np.zeros((t_ns.size, len(keys)), dtype=np.int64)
        for j, (s, o) in enumerate(zip(series, orders, strict=True)):
            idx[:, j] = np.searchsorted(np.array(s.stamps, dtype=np.int64)[o], t_ns, "right") - 1
        combos, inverse = np.unique(idx, axis=0, return_inverse=True)
        for c, row in enumerate(combos):
            edges = dict(self.static)
            for k, s, o, i in zip(keys, series, orders, row, strict=True):
                if i >= 0:
                    n = int(o[i])
                    fwd, *v = s.values[n]
                    a, b = k if fwd else k[::-1]
                    edges[k] = Transform(s.stamps[n], a, b, tuple(v[:3]), tuple(v[3:]))
            m = _chain(edges, parent, child)
            if m is not None:
                out[inverse.reshape(-1) == c] = m
        return out


class CameraPose(NamedTuple):
    """A camera's pose in the base frame, fixed or over time, and where it came from."""

    source: str  # tf_static | tf | params
    fixed: np.ndarray | None  # T_base_camera (4x4, metres) when it does not change
    buffer: TfBuffer | None  # else looked up at each frame time
    base_frame: str
    camera_frame: str
    path: str = ""  # the recording, named by an error found at lookup

    def at(self, t_ns: np.ndarray) -> np.ndarray:
        """Return T_base_camera at each integer ns time (N, 4, 4); NaN where none holds.

        A bad /tf transform met on the way (zero quaternion, a loop that disagrees) raises
        RecordingError: one error line, as for /tf_static.
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if self.fixed is not None:
            return np.broadcast_to(self.fixed, (t_ns.size, 4, 4)).copy()
        assert self.buffer is not None
        try:
            return self.buffer.track(self.base_frame, self.camera_frame, t_ns)
        except TransformError as err:
            chain = f"{self.base_frame} -> {self.camera_frame}"
            raise RecordingError(
                self.path, f"the transform chain {chain} is {err.word}: {err}"
            ) from err

    def describe(self, t_ns: int | None = None) -> dict[str, Any]:
        """Return {source, translation, rotation_xyzw} for metrics (/tf: at t_ns, else latest)."""
        t = np.iinfo(np.int64).max if t_ns is None else t_ns
        m = self.fixed if self.fixed is not None else self.at(np.array([t]))[0]
        if not np.all(np.isfinite(m)):
            return {"source": self.source, "translation": None, "rotation_xyzw": None}
        q = geometry.matrix_to_quat(m[:3, :3])
        return {
            "source": self.source,
            "translation": [round(float(v), 6) for v in m[:3, 3]],
            "rotation_xyzw": [round(float(v), 6) for v in q],
        }


def _transforms(rec: Any, topic: str, time_source: str) -> Iterator[tuple[int, Transform]]:
    """Yield (stamp ns, transform) of every TFMessage on a topic (header stamp or log time)."""
    for _raw, r, _err in rec.decoded([topic]):
        if isinstance(r, TFMessage):
            for tr in r.transforms:
                yield (tr.stamp if time_source == "header" and tr.stamp > 0 else r.log_time), tr


def camera_pose(
    rec: Any,
    path: object,
    *,
    topics: list[str],
    static_topic: str,
    tf_topic: str,
    time_source: str,
    base_frame: str,
    camera_frame: str,
    extrinsics: Extrinsics | None,
    section: str,
) -> CameraPose:
    """Return the camera's pose from /tf_static, else /tf, else params; raise RecordingError."""
    chain = f"{base_frame} -> {camera_frame}"
    static = _transforms(rec, static_topic, time_source) if static_topic in topics else ()
    buf = TfBuffer(tr for _t, tr in static)
    try:
        fixed = frame_pose(buf.static.values(), base_frame, camera_frame)
        if fixed is not None:
            return CameraPose("tf_static", fixed, None, base_frame, camera_frame)
        if tf_topic in topics:
            last = None
            for t, tr in _transforms(rec, tf_topic, time_source):  # streamed: /tf can be long
                buf.add([tr], [t])
                last = t if last is None else max(last, t)
            # every pair's latest transform holds after the last stamp: a chain there, or never
            at = np.array([last if last is not None else 0], dtype=np.int64)
            if last is not None and np.isfinite(buf.track(base_frame, camera_frame, at)).all():
                return CameraPose("tf", None, buf, base_frame, camera_frame, str(path))
    except TransformError as err:
        raise RecordingError(path, f"the transform chain {chain} is {err.word}: {err}") from err
    if extrinsics is not None:
        try:
            return CameraPose("params", extrinsics.matrix(), None, base_frame, camera_frame)
        except TransformError as err:
            raise RecordingError(path, f"params {section}.extrinsics: {err}") from err
    raise RecordingError(
        path,
        f"no pose of {camera_frame} in {base_frame}: give it on {static_topic} (roles.tf_static) "
        f"or {tf_topic} (roles.tf), or as {section}.extrinsics {{translation: [x, y, z], "
        f"rotation_xyzw: [x, y, z, w]}} in params.yaml (frames present: "
        f"{', '.join(buf.frames()) or 'none'})",
    )
