"""Decompression bombs and absurd intrinsics: refused before decoding, RSS bounded, one error line.

Two 20000 x 20000 RGB PNG frames of 1.1 MB each (1.2 GB of pixels each) and a JPEG whose SOF
claims 20000 x 20000 used to take head-pose to 3,983 MB of RSS; CameraInfo with fx = 1e-12 gave a
head pose with a 178 degree neutral pitch, fx = 1e300 no detections, a huge K a cv2.error traceback.
"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from pipeline import ROOT, params_file, run_cli

from stages.camera import frames
from stages.io.records import CameraInfo, CompressedImage, TFMessage, Transform
from stages.io.writer import RecordingWriter

SIDE = 20_000  # px, each side of a bomb frame
T0 = 1_700_000_000_000_000_000
FRAME_NS = 33_333_333
RSS_LIMIT_MB = 1024


def _chunk(kind: bytes, body: bytes) -> bytes:
    return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", zlib.crc32(kind + body))


def png_bomb(side: int = SIDE) -> bytes:
    """Return a valid side x side RGB PNG of black pixels, compressed about 1000:1."""
    row = bytes(1 + 3 * side)  # filter byte 0, then zeros
    z = zlib.compressobj(9)
    block = row * 64
    parts = [z.compress(block) for _ in range(side // 64)]
    parts += [z.compress(row) for _ in range(side % 64)]
    parts.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 2, 0, 0, 0)
    return (frames.PNG_SIGNATURE + _chunk(b"IHDR", ihdr) + _chunk(b"IDAT", b"".join(parts))
            + _chunk(b"IEND", b""))  # fmt: skip


def jpeg_bomb(side: int = SIDE) -> bytes:
    """Return a small real JPEG whose frame header (SOF0) is rewritten to side x side."""
    data = bytearray(cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))[1].tobytes())
    sof = data.index(b"\xff\xc0")
    struct.pack_into(">HH", data, sof + 5, side, side)
    return bytes(data)


@pytest.fixture(scope="module")
def bombs() -> dict[str, bytes]:
    return {"png": png_bomb(), "jpeg": jpeg_bomb()}


def _info(frame: str, k: tuple[float, ...], size: tuple[int, int] = (640, 480)) -> CameraInfo:
    w, h = size
    return CameraInfo(T0, T0, frame, h, w, "plumb_bob", (0.0,) * 5, k, (1, 0, 0, 0, 1, 0, 0, 0, 1),
                      (k[0], 0, k[2], 0, 0, k[4], k[5], 0, 0, 0, 1, 0))  # fmt: skip


K_OK = (500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0)


def write_recording(path: Path, images: list[bytes], k: tuple[float, ...] = K_OK) -> Path:
    """Write both cameras' topics: the same frames on each, one CameraInfo each, /tf_static."""
    with RecordingWriter(path) as w:
        w.write("/tf_static", TFMessage(T0, T0, (
            Transform(T0, "base_link", "camera_b_optical", (0.1, 0.2, 0.3), (0.0, 0.0, 0.0, 1.0)),
        )))  # fmt: skip
        for cam in ("a", "b"):
            w.write(f"/camera_{cam}/camera_info", _info(f"camera_{cam}_optical", k))
        for i, data in enumerate(images):
            t = T0 + i * FRAME_NS
            fmt = "png" if data.startswith(frames.PNG_SIGNATURE) else "jpeg"
            for cam in ("a", "b"):
                w.write(f"/camera_{cam}/image/compressed",
                        CompressedImage(t, t, f"camera_{cam}_optical", fmt, data))  # fmt: skip
    return path


def _small_jpeg() -> bytes:
    return cv2.imencode(".jpg", np.full((480, 640, 3), 90, np.uint8))[1].tobytes()


_MEASURE = (
    "import resource, subprocess, sys\n"
    "p = subprocess.run(sys.argv[1:], capture_output=True, text=True)\n"
    "sys.stderr.write(p.stderr)\n"
    "print(p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss // 1024)\n"
)


def run_measured(argv: list[str]) -> tuple[int, int, str]:
    """Run `reachcast ARGV` in a fresh process tree; return (exit status, peak RSS MB, stderr).

    The peak is ru_maxrss over the CLI process and every worker it waited for, measured from a
    helper process so that nothing else this test session started counts.
    """
    cli = [str(Path(sys.executable).with_name("reachcast")), *argv]
    got = subprocess.run([sys.executable, "-c", _MEASURE, *cli], capture_output=True, text=True,
                         cwd=ROOT, timeout=600)  # fmt: skip
    rc, mb = (int(v) for v in got.stdout.split())
    return rc, mb, got.stderr


@pytest.mark.parametrize(("command", "stage"), [("head-pose", "head_pose"),
                                                ("hand-track", "hand_track")])  # fmt: skip
def test_bomb_frames_are_dropped_unread_and_rss_stays_under_1gb(
    command: str, stage: str, bombs: dict[str, bytes], tmp_path: Path
) -> None:
    assert 1_000_000 < len(bombs["png"]) < 1_300_000  # the 1.1 MB frames
    ok = _small_jpeg()
    rec = write_recording(tmp_path / "bombs.mcap", [ok, bombs["png"], bombs["png"],
                                                    bombs["jpeg"], ok])  # fmt: skip
    params = params_file(tmp_path / "params.yaml", workers=2)
    out = tmp_path / f"{stage}.parquet"
    rc, peak_mb, err = run_measured([command, str(rec), "-o", str(out), "--params", str(params)])
    print(f"\n{command} on 3 bomb frames: peak RSS {peak_mb} MB")
    assert rc == 0, err
    assert peak_mb < RSS_LIMIT_MB
    m = json.loads(out.with_suffix(".metrics.json").read_text())
    assert m["rows_in"] == 5 and m["rows_kept"] == 2
    assert m["dropped"] == {"image_too_large": 3}


def test_max_image_pixels_is_the_per_role_cap(tmp_path: Path) -> None:
    """A 640 x 480 frame passes the default cap and is dropped under a cap of 640 x 479."""
    import yaml

    rec = write_recording(tmp_path / "small.mcap", [_small_jpeg()])
    params = params_file(tmp_path / "params.yaml")
    data = yaml.safe_load(params.read_text())
    data["head_pose"]["max_image_pixels"] = 640 * 479
    params.write_text(yaml.safe_dump(data))
    out = tmp_path / "hp.parquet"
    rc, err = run_cli(["head-pose", str(rec), "-o", str(out), "--params", str(params)])
    assert rc == 0, err
    m = json.loads(out.with_suffix(".metrics.json").read_text())
    assert m["dropped"] == {"image_too_large": 1} and m["rows_kept"] == 0
    out_b = tmp_path / "ht.parquet"  # hand_track keeps its own (default) cap
    rc, err = run_cli(["hand-track", str(rec), "-o", str(out_b), "--params", str(params)])
    assert rc == 0, err
    assert json.loads(out_b.with_suffix(".metrics.json").read_text())["rows_kept"] == 1


@pytest.mark.parametrize(
    ("k", "shown"),
    [
        ((1e-12, 0.0, 320.0, 0.0, 1e-12, 240.0, 0.0, 0.0, 1.0), "fx=1e-12"),
        ((1e300, 0.0, 320.0, 0.0, 1e300, 240.0, 0.0, 0.0, 1.0), "fx=1e+300"),
        ((1e30, 0.0, 1e30, 0.0, 1e30, 1e30, 0.0, 0.0, 1.0), "cx=1e+30"),  # the SQPnP traceback
        ((500.0, 0.0, 320.0, 0.0, 500.0, 2000.0, 0.0, 0.0, 1.0), "cy=2000"),
        ((float("nan"), 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0), "not finite"),
    ],
)
@pytest.mark.parametrize(
    ("command", "topic"),
    [("head-pose", "/camera_a/camera_info"), ("hand-track", "/camera_b/camera_info")],
)
def test_implausible_camera_info_is_one_error_line(
    command: str, topic: str, k: tuple[float, ...], shown: str, tmp_path: Path
) -> None:
    rec = write_recording(tmp_path / "k.mcap", [_small_jpeg()], k=k)
    out = tmp_path / "out.parquet"
    params = params_file(tmp_path / "params.yaml")
    rc, err = run_cli([command, str(rec), "-o", str(out), "--params", str(params)])
    assert rc == 1 and len(err) == 1, err
    assert err[0].startswith("error: ") and str(rec) in err[0]
    assert f"CameraInfo on {topic}" in err[0] and shown in err[0]
    assert not out.exists() and not out.with_suffix(".metrics.json").exists()


def test_implausible_params_intrinsics_name_the_key(tmp_path: Path) -> None:
    """Without CameraInfo, params intrinsics are checked against the first frame's size."""
    import yaml

    rec = tmp_path / "noinfo.mcap"
    with RecordingWriter(rec) as w:
        w.write("/camera_a/image/compressed", CompressedImage(T0, T0, "cam", "jpeg", _small_jpeg()))
    params = params_file(tmp_path / "params.yaml")
    data = yaml.safe_load(params.read_text())
    data["head_pose"]["intrinsics"] = [500.0, 500.0, 900.0, 240.0]  # cx beyond the 640 px width
    params.write_text(yaml.safe_dump(data))
    rc, err = run_cli(["head-pose", str(rec), "-o", str(tmp_path / "o.parquet"),
                       "--params", str(params)])  # fmt: skip
    assert rc == 1 and len(err) == 1, err
    assert "params head_pose.intrinsics" in err[0] and "640x480" in err[0] and "cx=900" in err[0]
