"""reachcast: turn robot-interaction recordings (MCAP files, ROS 1 bags, rosbag2 folders) into
feature tables, datasets, models and a report. Each command below does one step; `dvc repro`
runs them all (see README.md)."""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from stages.core import interrupts
from stages.core.errors import ReachcastError, printable

# command -> module; each module defines run(args) -> int, except the per-recording commands,
# whose module declares STAGE (stages/runner.py) or run_recording(recording, output, params)
COMMANDS: dict[str, str] = {
    "simulate": "stages.pipeline.sample",
    "inspect": "stages.tools.inspect_recording",
    "ingest": "stages.pipeline.ingest",
    "head-pose": "stages.pipeline.head_pose",
    "hand-track": "stages.pipeline.hand_track",
    "ee-labels": "stages.pipeline.ee_labels",
    "glove": "stages.pipeline.glove",
    "roles": "stages.tools.roles_guess",
    "report": "stages.pipeline.report",
    "annotate": "stages.tools.annotate",
    "export": "stages.pipeline.export_lerobot",
}


# command -> its one-line help, so `reachcast --help` imports no stage (tests check it matches
# each module's docstring)
HELP: dict[str, str] = {
    "simulate": "Simulate the sample recordings: reaching sessions and glove-pose sessions, with "
    "truth.",
    "inspect": "Show a recording's topics, types, counts, rates, time range and any problems "
    "found.",
    "ingest": "Decode each topic role of a recording into a typed Parquet table, plus a manifest.",
    "head-pose": "Head pose (roll, pitch, yaw) per camera-a frame: FaceMesh landmarks, PnP, "
    "neutral offset.",
    "hand-track": "Hand trajectory per camera-b frame: glove ArUco marker -> IPPE pose -> "
    "base_link metres.",
    "ee-labels": "End-effector position per joint state, in base_link (the reach end-point "
    "labels' source).",
    "glove": "Rokoko glove frames -> the 24 Shadow Hand joint angles at 10 fps, in degrees and "
    "normalized.",
    "roles": "Guess a recording's topic roles from message types and names; print a ready "
    "`roles:` block.",
    "report": "Write reports/index.html: one offline page with the data, the models and the "
    "run's identity.",
    "annotate": "Write one session as an annotated MCAP for Foxglove: frames, overlays, "
    "transforms, logs.",
    "export": "Export the reach and hand_motion datasets as LeRobot v3.0 folders, videos "
    "included.",
}


# Each command's arguments (besides --params) are declared here rather than in its module, so
# that parsing, usage errors and `--help` import nothing but argparse: a stage module pulls in
# polars, numpy, OpenCV, pinocchio, scipy or torch, 0.3 to 5 s before its first line of work.


RECORDING = "recording: MCAP file, ROS 1 bag or rosbag2 folder"


def _recording_arguments(parser: argparse.ArgumentParser) -> None:
    """The per-recording table commands: one recording and the output table."""
    parser.add_argument("recording", type=Path, help=RECORDING)
    parser.add_argument("-o", "--output", type=Path, required=True, help="OUT.parquet")


def _simulate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("out_dir", type=Path, help="output folder (e.g. data/raw/sample)")
    parser.add_argument("--participants", type=int, help="number of participants")
    parser.add_argument(
        "--trials", type=int, help="reaching trials in all (split over participants)"
    )
    parser.add_argument("--seed", type=int, help="random seed")
    parser.add_argument("--workers", type=int, help="worker processes (0: one per core)")
    parser.add_argument("--small", action="store_true", help="a tiny preset for tests")
    parser.add_argument("--preset", choices=("lab", "clean"), help="override sample.preset")


def _inspect_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path)
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def _ingest_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True, help="output folder")


def _roles_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help=RECORDING)


def _report_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", type=Path, default=Path("."),
                        help="repository root holding reports/ and data/ (default .)")
    parser.add_argument("-o", "--output", type=Path, default=None,
                        help="page to write (default ROOT/reports/index.html; with --against "
                        "ROOT/reports/compare/index.html, outside DVC's outputs)")
    parser.add_argument("--against", metavar="REV", default=None,
                        help="git revision whose reports/metrics/*.json to compare against")


def _annotate_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("recording", type=Path, help=f"{RECORDING} (the session)")
    parser.add_argument("-o", "--output", type=Path, required=True, help="OUT.mcap")
    parser.add_argument("--no-images", dest="images", action="store_false",
                        help="leave the camera frames out (overlays stay)")
    parser.add_argument("--models", type=Path, default=Path("data/models"),
                        help="folder of <model>/predictions.parquet (default data/models; "
                        "skipped when absent)")  # fmt: skip
    parser.add_argument("--forecaster", default=None,
                        help="motion model whose 500 ms forecast to plot (default: the first of "
                        "gru, lstm, stable_var, var, transformer trained under --models)")
    parser.add_argument("--datasets", type=Path, default=Path("data/datasets"),
                        help="folder of hand_motion.norm.json and splits.json (default "
                        "data/datasets)")  # fmt: skip
    parser.add_argument("--recompute", action="store_true",
                        help="compute the head pose, hand track, ee and glove tables from the "
                        "recording even where data/features holds them up to date")


def _export_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("format", choices=("lerobot",), help="target format")
    parser.add_argument("--out", dest="output", type=Path, required=True,
                        help="folder to write reach/ and hand_motion/ into")
    parser.add_argument("--interim", type=Path, default=Path("data/interim"),
                        help="ingest's folder (trial events, image indexes, manifests)")
    parser.add_argument("--features", type=Path, default=Path("data/features"),
                        help="folder of hand_track/, head_pose/ and ee/ tables")
    parser.add_argument("--datasets", type=Path, default=Path("data/datasets"),
                        help="folder of reach.parquet, hand_motion.parquet and its norm.json")
    parser.add_argument("--metrics", type=Path, default=Path("reports/metrics/export_lerobot.json"),
                        help="metrics JSON to write")


ARGUMENTS: dict[str, Callable[[argparse.ArgumentParser], None]] = {
    "simulate": _simulate_arguments,
    "inspect": _inspect_arguments,
    "ingest": _ingest_arguments,
    "head-pose": _recording_arguments,
    "hand-track": _recording_arguments,
    "ee-labels": _recording_arguments,
    "glove": _recording_arguments,
    "roles": _roles_arguments,
    "report": _report_arguments,
    "annotate": _annotate_arguments,
    "export": _export_arguments,
}


def configure(command: str, parser: argparse.ArgumentParser) -> None:
    """Add `command`'s own arguments (every command also takes --params) to parser."""
    ARGUMENTS[command](parser)


def build_parser() -> argparse.ArgumentParser:
    """Build the parser of every command without importing any command's module (ARGUMENTS);
    main imports the chosen one once the arguments have parsed."""
    parser = argparse.ArgumentParser(prog="reachcast", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name in COMMANDS:
        p = sub.add_parser(name, help=HELP.get(name, ""), description=HELP.get(name, ""))
        p.add_argument("--params", default="params.yaml", help="params file (default params.yaml)")
        configure(name, p)
    return parser


def guarded(fn: Callable[[], int | None], *, settle: bool = False) -> int:
    """Run fn, turning a ReachcastError or OSError into one `error:` line and exit status 1.

    SIGINT and SIGTERM unwind through every `finally` (workers stopped, temps removed), so
    outputs stay untouched or complete; while an output is written or renamed they are held
    until it is (stages.core.interrupts). A file-size limit gives EFBIG instead of killing us.
    `settle`: this is the process's command: once its outcome is decided, later signals are
    ignored (the exit status stays the outcome's).
    """
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    previous = interrupts.raising()
    try:
        try:
            return int(fn() or 0)
        finally:
            if settle:
                interrupts.settle()
    except ReachcastError as err:
        print(f"error: {printable(str(err))}", file=sys.stderr)
        return 1
    except OSError as err:  # a write or read the OS refused (disk full, EFBIG, EROFS, EACCES)
        where = err.filename if err.filename is not None else "I/O"
        why = err.strerror or type(err).__name__
        print(f"error: {printable(str(where))}: {printable(why)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except interrupts.Terminated:
        print("error: terminated", file=sys.stderr)
        return 143
    finally:
        if not settle:
            interrupts.restore(previous)


def _configure(module: Any, parser: argparse.ArgumentParser) -> None:
    """Add a stage module's arguments: its command's (ARGUMENTS), else its own configure."""
    spec = getattr(module, "__spec__", None)  # under `python -m`, __name__ is "__main__"
    name = spec.name if spec is not None else module.__name__
    command = next((c for c, m in COMMANDS.items() if m == name), None)
    if command is not None:
        configure(command, parser)
    else:
        module.configure(parser)


def run_on(module: Any, recording: Path, output: Path, params: str | Path) -> int:
    """Run a per-recording command on one recording, as `reachcast CMD REC -o OUT` does.

    The DVC stages (stages.per_recording) call this directly: no argument parsing in between.
    """
    stage = getattr(module, "STAGE", None)

    def call() -> int:
        if stage is not None:
            stage.run(recording, output, params)
        else:
            module.run_recording(recording, output, params)
        return 0

    return _checked(module, recording, output, params, call)


def run_command(module: Any, args: argparse.Namespace) -> int:
    """Run the command the parsed `args` name (see _checked)."""
    if hasattr(module, "STAGE") or hasattr(module, "run_recording"):
        return run_on(module, args.recording, args.output, args.params)
    return _checked(module, getattr(args, "recording", None), getattr(args, "output", None),
                    getattr(args, "params", None), lambda: module.run(args))


def _checked(module: Any, recording: Path | None, output: Path | None, params: str | Path | None,
             call: Callable[[], int | None]) -> int:
    """Check the command's output paths against its input, then run it as one result.

    Every table and metrics file the command writes is renamed into place together when it
    succeeds (stages.core.outputs); on failure none is.
    """
    from stages.core import outputs

    if output is not None:
        inputs = [Path(recording)] if recording is not None else []
        if params:
            inputs.append(Path(params))
        folder = bool(getattr(module, "OUTPUT_IS_FOLDER", False))
        outputs.check_output(output, inputs, folder=folder)
        if not folder:
            outputs.check_output(outputs.metrics_path(output), inputs)
        protected, own = _protected(module, params)
        outputs.check_not_pipeline(output, protected, folder=folder, own=own)
        if hasattr(module, "STAGE"):  # a table stage writes its metrics beside the table
            outputs.check_not_pipeline(outputs.metrics_path(output), protected, own=own)
    from stages.io import base

    base.forget_salvages()
    try:
        with outputs.one_result():
            return int(call() or 0)
    finally:
        announce_salvages(base.salvages_seen())


def _protected(module: Any, params: str | Path | None
               ) -> tuple[list[tuple[Path, str]], list[Path]]:  # fmt: skip
    """Return the paths this command's `-o` may not touch (stages.core.outputs.pipeline_paths)."""
    from stages.core import outputs
    from stages.core.code_deps import ROOT

    spec = getattr(module, "__spec__", None)  # `python -m` runs a module as __main__
    name = spec.name if spec is not None else module.__name__
    raw_dir = None
    if params and Path(params).is_file():
        try:
            from stages.core.params import load_yaml

            dataset = load_yaml(params).get("dataset")
            raw_dir = dataset.get("raw_dir") if isinstance(dataset, dict) else None
        except ReachcastError:
            raw_dir = None  # the command's own params check names what is wrong
    return outputs.pipeline_paths(ROOT, name, raw_dir if isinstance(raw_dir, str) else None,
                                  params)


def announce_salvages(seen: dict[str, dict[str, Any]]) -> None:
    """Print one `warning:` line per damaged recording read, naming what was lost."""
    from stages.io.base import describe_record

    for path, record in sorted(seen.items()):
        lost = describe_record(record)
        if lost:
            print(f"warning: {printable(path)}: damaged recording, salvaged: {printable(lost)}",
                  file=sys.stderr)


def stage_main(module: Any, prog: str, argv: Sequence[str] | None = None) -> int:
    """Run one stage module as `python -m`: --params, the module's own arguments, guarded run."""
    parser = argparse.ArgumentParser(prog=prog, description=module.__doc__)
    parser.add_argument("--params", default="params.yaml", help="params file (default params.yaml)")
    _configure(module, parser)
    args = parser.parse_args(argv)
    if argv is None:  # the process's one command (not a test calling in)
        interrupts.settle_on_commit()
    return guarded(lambda: run_command(module, args), settle=argv is None)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    args = build_parser().parse_args(argv)
    module = importlib.import_module(COMMANDS[args.command])
    if argv is None:  # the process's one command (not a test calling in)
        interrupts.settle_on_commit()
    return guarded(lambda: run_command(module, args), settle=argv is None)


if __name__ == "__main__":
    raise SystemExit(main())
