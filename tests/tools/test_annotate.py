"""reachcast annotate: the MCAP read back with the mcap reader and the schemas' own decoders."""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from stages.cli import main
from stages.core import geometry
from stages.io.roles import Roles
from stages.kinematics.rokoko import SHADOW_JOINTS
from stages.pipeline import ee_labels, glove, hand_track, head_pose
from stages.tools import annotate_layers

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "faults"))
import inject as inj

PARAMS = "roles: {}\nhead_pose: {workers: 1}\nhand_track: {workers: 1}\n"


def _read(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """Return topic -> [(log time ns, decoded message)]: protobuf by its decoder, JSON parsed."""
    out: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, ch, msg in reader.iter_messages():
            if ch.message_encoding == "json":
                assert schema is not None and schema.encoding == "jsonschema"
                out[ch.topic].append((msg.log_time, json.loads(msg.data)))
        f.seek(0)
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        protobuf = [c.topic for c in reader.get_summary().channels.values()  # type: ignore[union-attr]
                    if c.message_encoding == "protobuf"]  # fmt: skip
        for _s, ch, msg, dec in reader.iter_decoded_messages(topics=protobuf):
            if ch.message_encoding == "protobuf":
                out[ch.topic].append((msg.log_time, dec))
    return {k: sorted(v, key=lambda x: x[0]) for k, v in out.items()}


def _matrix(tr: Any) -> np.ndarray:
    m = np.eye(4)
    q = np.array([tr.rotation.x, tr.rotation.y, tr.rotation.z, tr.rotation.w])
    m[:3, :3] = geometry.quat_to_matrix(q)
    m[:3, 3] = (tr.translation.x, tr.translation.y, tr.translation.z)
    return m


def _transforms(msgs: dict[str, list[tuple[int, Any]]], child: str) -> dict[int, np.ndarray]:
    return {t: _matrix(m) for t, m in msgs["/tf"] if m.child_frame_id == child}


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A small all-roles session with one corrupt hand frame, and its params file."""
    d = tmp_path_factory.mktemp("annotate")
    msgs = inj.flip_jpeg_bytes(inj.session_messages(frames=8), inj.HAND_TOPIC, {5})
    rec = inj.write(d / "p01-reach.mcap", msgs)
    params = d / "params.yaml"
    params.write_text(PARAMS)
    return rec, params


@pytest.fixture(scope="module")
def written(session: tuple[Path, Path]) -> tuple[Path, dict[str, list[tuple[int, Any]]]]:
    rec, params = session
    out = rec.with_name("annotated.mcap")
    # --models: an empty folder, so the repository's own predictions for a p01-reach never join in
    assert main(["annotate", str(rec), "-o", str(out), "--params", str(params), "--models",
                 str(rec.with_name("no-models"))]) == 0
    return out, _read(out)


def test_every_channel_decodes_and_is_monotonic(written: tuple[Path, Any]) -> None:
    _, msgs = written
    expected = {"/tf", "/face_camera/image", "/hand_camera/image", "/face_camera/annotations",
                "/hand_camera/annotations", "/glove/shadow_hand", "/log", "/scene"}  # fmt: skip
    assert set(msgs) == expected
    for topic, items in msgs.items():
        times = [t for t, _ in items]
        assert times == sorted(times), topic
        assert all(m is not None for _, m in items), topic
    with written[0].open("rb") as f:
        assert make_reader(f).get_header().library == "reachcast annotate"


def test_transforms_compose_to_feature_positions(session: tuple[Path, Path],
                                                 written: tuple[Path, Any]) -> None:  # fmt: skip
    rec, _ = session
    msgs = written[1]
    hand, _ = hand_track.hand_track(rec, hand_track.HandTrackParams(workers=1), Roles())
    marker = _transforms(msgs, "hand_marker")
    ok = hand.filter(pl.col("x").is_not_null())
    assert len(marker) == ok.height > 0
    for t, x, y, z in ok.select("time_ns", "x", "y", "z").iter_rows():
        np.testing.assert_allclose(marker[t][:3, 3], (x, y, z), atol=1e-6)
    head, _ = head_pose.head_pose(rec, head_pose.HeadPoseParams(workers=1), Roles())
    cam = _transforms(msgs, "camera_a_optical")
    (t_cam,) = cam.values()  # /tf_static: published once
    heads = _transforms(msgs, "head")
    found = head.filter(pl.col("face_found"))
    assert len(heads) == found.height > 0
    for row in found.iter_rows(named=True):
        p = t_cam @ np.array([row["head_x_m"], row["head_y_m"], row["head_z_m"], 1.0])
        np.testing.assert_allclose(heads[row["time_ns"]][:3, 3], p[:3], atol=1e-6)
    ee, _ = ee_labels.ee_labels(rec, ee_labels.EeParams(), Roles())
    tool = _transforms(msgs, "tool0")
    assert len(tool) == ee.height
    for t, x, y, z in ee.select("time_ns", "x", "y", "z").iter_rows():
        np.testing.assert_allclose(tool[t][:3, 3], (x, y, z), atol=1e-6)
    assert set(_transforms(msgs, "camera_b_optical")) == {int(hand["time_ns"][0])}


def test_annotation_counts_equal_detection_counts(session: tuple[Path, Path],
                                                  written: tuple[Path, Any]) -> None:  # fmt: skip
    rec, _ = session
    msgs = written[1]
    hand, hm = hand_track.hand_track(rec, hand_track.HandTrackParams(workers=1), Roles())
    head, _ = head_pose.head_pose(rec, head_pose.HeadPoseParams(workers=1), Roles())
    hand_ann = [m for _, m in msgs["/hand_camera/annotations"]]
    face_ann = [m for _, m in msgs["/face_camera/annotations"]]
    assert len(hand_ann) == hand.height == 7  # one frame corrupt
    assert sum(len(a.points) == 1 for a in hand_ann) == int(hand["detected"].sum()) == 7
    assert len(face_ann) == head.height == 8
    assert sum(len(a.points) == 4 for a in face_ann) == int(head["face_found"].sum()) > 0
    oval = next(a for a in face_ann if a.points).points[0]
    assert len(oval.points) == len(annotate_layers.FACE_OVAL)
    # every annotation is stamped like its frame, so Foxglove draws it on that frame
    images = msgs["/hand_camera/image"]
    frames = {m.timestamp.seconds * 10**9 + m.timestamp.nanos for _, m in images}
    assert {t for t, _ in msgs["/hand_camera/annotations"]} == frames
    assert hm["dropped"] == {"corrupt_compressed_image": 1}


def test_logs_trials_and_drops(written: tuple[Path, Any]) -> None:
    logs = [m.message for _, m in written[1]["/log"]]
    assert [x for x in logs if x.startswith("trial")] == [
        "trial 1 start (events)", "trial 1 end (events)",
        "trial 2 start (events)", "trial 2 end (events)"]  # fmt: skip
    assert logs.count("frame dropped: corrupt_compressed_image") == 1
    assert "1 row(s) dropped: corrupt_compressed_image" in logs


def test_glove_angles_and_scene(session: tuple[Path, Path], written: tuple[Path, Any]) -> None:
    rec, _ = session
    df, _ = glove.glove(rec, glove.GloveParams(), Roles())
    rows = written[1]["/glove/shadow_hand"]
    assert [t for t, _ in rows] == df["time_ns"].to_list()
    assert set(rows[-1][1]) == set(SHADOW_JOINTS)
    assert rows[-1][1]["FF3"] == pytest.approx(df["FF3_deg"][-1])
    scenes = [m for _, m in written[1]["/scene"]]
    assert scenes and all(len(s.entities) == 1 for s in scenes)
    assert {s.entities[0].id for s in scenes} <= {"trial-1", "trial-2"}
    last = scenes[-1].entities[0]
    assert len(last.spheres) == 1 and last.frame_id == "base_link"  # no model predictions here


def test_no_images_and_same_bytes(session: tuple[Path, Path], tmp_path: Path) -> None:
    rec, params = session
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    for out in (a, b):
        assert main(["annotate", str(rec), "-o", str(out), "--params", str(params),
                     "--no-images"]) == 0  # fmt: skip
    assert a.read_bytes() == b.read_bytes()
    msgs = _read(a)
    assert "/face_camera/image" not in msgs and "/hand_camera/image" not in msgs
    assert len(msgs["/hand_camera/annotations"]) == 7
    assert a.stat().st_size < rec.stat().st_size / 4


def test_joints_and_glove_only(tmp_path: Path) -> None:
    msgs = [m for m in inj.session_messages(frames=8)
            if m.topic in (inj.JOINTS, inj.GLOVE)]  # fmt: skip
    rec = inj.write(tmp_path / "p02-poses.mcap", msgs)
    params = tmp_path / "params.yaml"
    params.write_text(PARAMS)
    out = tmp_path / "out.mcap"
    assert main(["annotate", str(rec), "-o", str(out), "--params", str(params)]) == 0
    got = _read(out)
    assert set(got) == {"/tf", "/glove/shadow_hand"}
    assert {m.child_frame_id for _, m in got["/tf"]} == {"tool0"}
    assert len(got["/tf"]) == 100


def test_predictions_become_spheres(session: tuple[Path, Path], tmp_path: Path) -> None:
    rec, params = session
    d = tmp_path / "models" / "traj_mlp"
    d.mkdir(parents=True)
    rows = [{"model": "traj_mlp", "protocol": "seed", "fold": "seed", "fraction": f,
             "session": "p01-reach", "trial": 1, "participant": "p01", "split": "test",
             "pred_x": 0.1 * f, "pred_y": 0.0, "pred_z": 0.5, "label_x": 0.3, "label_y": 0.1,
             "label_z": 0.4} for f in (0.1, 0.5, 1.0)]  # fmt: skip
    pl.DataFrame(rows).write_parquet(d / "predictions.parquet")
    out = tmp_path / "p.mcap"
    assert main(["annotate", str(rec), "-o", str(out), "--params", str(params), "--no-images",
                 "--models", str(tmp_path / "models")]) == 0  # fmt: skip
    scenes = [m.entities[0] for _, m in _read(out)["/scene"] if m.entities[0].id == "trial-1"]
    assert scenes
    actual = scenes[-1].spheres[0].pose.position
    assert (actual.x, actual.y, actual.z) == pytest.approx((0.3, 0.1, 0.4))
    counts = [len(e.spheres) - 1 for e in scenes]
    assert counts == sorted(counts) and 1 <= counts[-1] <= 3


def test_bad_recording_is_one_error_line(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_bytes(b"not a recording")
    assert main(["annotate", str(bad), "-o", str(tmp_path / "o.mcap")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")
    assert not (tmp_path / "o.mcap").exists()


def test_layout_opens_the_written_channels(written: tuple[Path, Any]) -> None:
    path = Path(annotate_layers.__file__).with_name("annotate_layout.json")
    layout = json.loads(path.read_text())
    panels = layout["configById"]
    assert {k.split("!")[0] for k in panels} == {"Image", "3D", "Plot", "RosOut"}
    topics = set(written[1])
    for key in ("Image!face", "Image!hand"):
        mode = panels[key]["imageMode"]
        assert mode["imageTopic"] in topics and set(mode["annotations"]) <= topics
    paths = [p["value"] for p in panels["Plot!glove"]["paths"]]
    assert paths == [f"/glove/shadow_hand.{j}" for j in SHADOW_JOINTS]
    assert panels["RosOut!log"]["topicToRender"] == "/log"
    assert "/scene" in panels["3D!scene"]["topics"]


def test_a_long_trials_path_stays_bounded_in_every_scene_update() -> None:
    """Each update draws the path's last PATH_POINTS points: its size does not grow with the
    trial (it used to carry the whole path so far: memory grew as trials x frames squared)."""
    from types import SimpleNamespace

    from stages.tools.annotate import PATH_POINTS, scene_messages

    n = 3 * PATH_POINTS
    t = np.arange(n, dtype=np.int64) * 33_000_000
    hand = SimpleNamespace(table=pl.DataFrame({"time_ns": t, "x": np.linspace(0, 1, n),
                                               "y": np.zeros(n), "z": np.zeros(n)}))
    trials = pl.DataFrame({"trial": [1], "start_ns": [0], "end_ns": [int(t[-1])]})
    msgs = scene_messages(SimpleNamespace(hand=hand, trials=trials, cut="events"), None, "base")
    assert len(msgs) == n
    sizes = [len(m[3].entities[0].lines[0].points) if m[3].entities[0].lines else 0
             for m in msgs]
    assert sizes[:3] == [0, 2, 3] and max(sizes) == PATH_POINTS and sizes[-1] == PATH_POINTS
    last = msgs[-1][3].entities[0].lines[0].points
    assert last[-1].x == pytest.approx(1.0)
    assert last[0].x == pytest.approx((n - PATH_POINTS) / (n - 1))


PIPELINE_PARAMS = PARAMS + "ee_labels: {}\nglove: {}\ndataset: {raw_dir: raw}\n"


def _pipeline_features(root: Path) -> None:
    """Run the four per-recording stages as dvc.yaml wires them, into root/data/features."""
    from stages.per_recording import main as per_recording
    from stages.tools.annotate_features import wiring

    for command in ("head-pose", "hand-track", "ee-labels", "glove"):
        w = wiring(command, root / "dvc.yaml")
        assert w is not None, command
        assert per_recording([command, "--out", str(w.out), "--params", "params.yaml",
                              "--sections", *w.sections, "--perf-dir", "perf"]) == 0


def test_reads_up_to_date_features_and_recomputes_otherwise(
        session: tuple[Path, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture) -> None:  # fmt: skip
    """Issue 29: tables the pipeline wrote for this recording, params and code are read, not
    computed again; the same MCAP either way; a changed section or --recompute computes."""
    from stages.tools import annotate

    rec, _params = session
    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / rec.name).write_bytes(rec.read_bytes())
    (tmp_path / "dvc.yaml").write_text((Path(__file__).parents[2] / "dvc.yaml").read_text())
    (tmp_path / "params.yaml").write_text(PIPELINE_PARAMS)
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("REACHCAST_STATE_DIR", str(tmp_path / "state"))
    _pipeline_features(tmp_path)
    capsys.readouterr()
    calls: list[str] = []
    for name in ("head_pose", "hand_track"):  # count the stage functions annotate calls
        mod = getattr(annotate_layers, name)
        real = getattr(mod, name)
        monkeypatch.setattr(mod, name, lambda *a, _r=real, _n=name: calls.append(_n) or _r(*a))
    recording = raw / rec.name
    assert main(["annotate", str(recording), "-o", "read.mcap", "--params", "params.yaml",
                 "--no-images"]) == 0
    assert ("tables read from data/features: ee-labels, glove, hand-track, head-pose"
            in capsys.readouterr().out)
    assert calls == []  # neither camera stage ran
    annotate.annotate(recording, Path("computed.mcap"), "params.yaml", images=False,
                      recompute=True)
    assert calls == ["head_pose", "hand_track"]
    assert Path("read.mcap").read_bytes() == Path("computed.mcap").read_bytes()
    # a changed head_pose param (not a speed-only one): that table is stale, the others not
    (tmp_path / "params.yaml").write_text(PIPELINE_PARAMS.replace(
        "{workers: 1}", "{workers: 1, jump_deg: 12.5}", 1))
    calls.clear()
    summary = annotate.annotate(recording, Path("stale.mcap"), "params.yaml", images=False)
    assert calls == ["head_pose"] and summary["reused"] == ["ee-labels", "glove", "hand-track"]
    # a table edited since its stamp: computed, with the warning the stages give
    (tmp_path / "params.yaml").write_text(PIPELINE_PARAMS)
    table = tmp_path / "data" / "features" / "hand_track" / "p01-reach.parquet"
    table.write_bytes(table.read_bytes() + b"\0")
    calls.clear()
    summary = annotate.annotate(recording, Path("edited.mcap"), "params.yaml", images=False)
    assert calls == ["hand_track"] and "hand-track" not in summary["reused"]
