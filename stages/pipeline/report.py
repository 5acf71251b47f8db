"""Write reports/index.html: one offline page with the data, the models and the run's identity."""

from __future__ import annotations

import argparse
import base64
import hashlib
import os
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from stages.core.params import at_least, load_section, param
from stages.plots.scatter3d import SCRIPT
from stages.plots.svg import esc
from stages.report import difficulty as rd
from stages.report import forecast as rf
from stages.report import models as rm
from stages.report import provenance as rp
from stages.report import search as rse
from stages.report import session as rsp
from stages.report.inputs import Inputs, gather
from stages.report.sections import (
    against_section,
    bench_section,
    dataset_section,
    identity_section,
)


@dataclass(frozen=True)
class ReportParams:
    """params.yaml `report`."""

    title: str = "reachcast report"
    table_fraction: float = param(1.0, gt=0, le=1)  # observed fraction of Table 5.1
    max_scatter_points: int = at_least(0, default=300)  # test end-points drawn per 3D figure
    max_diff_rows: int = at_least(0, default=200)  # changed metrics listed per model vs baseline
    # our model -> the thesis's Table 5.1 column it reproduces
    thesis_columns: dict[str, str] = field(default_factory=lambda: {
        "gaze_mlp": "Gaze-EE", "traj_mlp": "Traj-EE", "fusion_mlp": "Gaze, Traj-EE",
        "fusion_mlp_oof": "Gaze, Traj-EE"})
    # our model -> the seed report's Table 3 column it reproduces
    report_columns: dict[str, str] = field(default_factory=lambda: {
        "var": "Linear", "stable_var": "Stable Linear"})
    # the sample that the committed reports/bench.json and reports/search/ were measured on (the
    # default): beside a run of another size their figures are folded away, marked
    figures_measured_on: dict[str, int] = field(default_factory=lambda: {
        "participants": 5, "trials": 330})


CSS = """
:root { --ink: #1b1b1b; --muted: #5a5a5a; --rule: #d0d0d0; --band: #f4f4f4; }
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: var(--ink);
  max-width: 1180px; margin: 0 auto; padding: 0 20px 60px; }
h1 { margin: 24px 0 4px; } h2 { border-bottom: 2px solid var(--ink); padding-bottom: 2px;
  margin-top: 40px; } h3 { margin: 22px 0 8px; }
nav ol { columns: 3; font-size: 14px; padding-left: 20px; }
table { border-collapse: collapse; margin: 8px 0 16px; font-size: 13.5px; }
th, td { border-bottom: 1px solid var(--rule); padding: 3px 9px; text-align: left;
  vertical-align: top; }
thead th { border-bottom: 2px solid var(--ink); background: var(--band); }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
td.seed { color: #6b4a00; background: #fbf6ea; }
.ci { color: var(--muted); font-size: 12px; } .up { color: #a33; } .down { color: #26733d; }
.met { color: #26733d; font-weight: 600; } .unmet { color: #a33; font-weight: 600; }
.elsewhere { border-left: 4px solid #b7791f; background: #fdf6e7; padding: 4px 10px; }
.na { color: var(--muted); font-style: italic; border-left: 3px solid var(--rule);
  padding-left: 8px; }
.problems { border: 2px solid #a33; padding: 6px 12px; }
details { margin: 4px 0 14px; } summary { cursor: pointer; color: var(--muted); }
figure.fig { display: inline-flex; flex-direction: column; margin: 8px 18px 18px 0;
  vertical-align: top; }
figcaption { font-size: 13px; color: var(--muted); width: 0; min-width: 100%; }
.grid { display: flex; flex-wrap: wrap; }
pre.params { background: var(--band); padding: 10px; font-size: 12.5px; overflow-x: auto;
  white-space: pre-wrap; overflow-wrap: anywhere; max-width: 100%; box-sizing: border-box; }
svg.chart { max-width: 100%; height: auto; font-size: 12px; }
svg .grid { stroke: #e4e4e4; } svg .frame { fill: none; stroke: #888; }
svg .ttl { font-weight: 600; font-size: 13px; } svg .tk { fill: #444; font-size: 11px; }
svg .ax { fill: #222; } svg .lg { font-size: 11.5px; } svg .cv { font-size: 11px; }
svg.s3d { cursor: grab; touch-action: none; } svg.s3d .bg { fill: #fbfbfb; stroke: #ccc; }
svg.s3d .axis { stroke: #777; } svg.s3d .axl { font-size: 11px; fill: #333; }
svg.s3d line.e { stroke: #999; stroke-width: 0.8; }
@media print {
  body { max-width: none; font-size: 11pt; } nav { display: none; }
  h2, h3 { break-after: avoid; page-break-after: avoid; }
  figure.fig, table, tr { break-inside: avoid; page-break-inside: avoid; }
  .grid { display: block; } svg .hint { display: none; }
  svg.s3d { cursor: auto; } a { color: inherit; text-decoration: none; }
}
"""


def _csp_hash(text: str) -> str:
    digest = hashlib.sha256(text.encode()).digest()
    return "'sha256-" + base64.b64encode(digest).decode() + "'"


def sections(inputs: Inputs, p: ReportParams) -> list[tuple[str, str, str]]:
    """Return the page's (anchor, heading, body) sections in reading order."""

    def bench(body: str, *, size_bound: bool = True) -> str:
        return rp.mark(inputs, body, path="reports/bench.json", command="make bench",
                       data=inputs.bench, measured_on=p.figures_measured_on,
                       size_bound=size_bound)

    out = [
        ("data", "Dataset", dataset_section(inputs) + rsp.links(rsp.session_names(inputs.root))),
        ("reach-table", "Reach end-point errors (thesis Table 5.1 layout)",
         rm.reach_table_section(inputs, p.thesis_columns, p.table_fraction,
                                rd.kept_line(inputs))),
        ("trials", "Reaching trials in and kept", rd.trials_section(inputs)),
        ("difficulty", "Reach errors by difficulty",
         rd.difficulty_section(inputs, p.table_fraction)),
        ("fraction", "Error against the observed fraction", rm.fraction_section(inputs)),
        ("endpoints", "Actual and predicted end-points in 3D",
         rm.scatter_section(inputs, p.table_fraction, p.max_scatter_points)),
        ("loss", "Loss curves", rm.loss_section(inputs)),
        ("forecast", "Hand-motion forecasting: MAE over poses and horizons",
         rf.forecast_section(inputs)),
        ("spectral", "Spectral radius of the linear models (report Table 3)",
         rf.spectral_section(inputs, p.report_columns)),
        ("fingertip", "Fingertip errors", rf.fingertip_section(inputs)),
        ("latency", "Inference latency", bench(rf.latency_section(inputs), size_bound=False)),
        ("search", "Hyperparameter search (report 5.1.1)",
         rp.mark(inputs, rse.search_section(inputs), path=rse.SEARCH_DIR.as_posix() + "/",
                 command="python -m stages.tools.search --collect",
                 data=None,
                 measured_on=p.figures_measured_on)),
    ]
    if inputs.against:
        out.append(("against", f"Difference against {inputs.against}",
                    against_section(inputs, p.max_diff_rows)))
    out.append(("bench", "Benchmarks", bench(bench_section(inputs))))
    out.append(("identity", "Run identity", identity_section(inputs)))
    return out


def render(inputs: Inputs, p: ReportParams) -> str:
    """Return the whole page: same inputs and params give the same bytes."""
    body = sections(inputs, p)
    csp = (f"default-src 'none'; script-src {_csp_hash(SCRIPT)}; style-src {_csp_hash(CSS)}; "
           "img-src data:; base-uri 'none'; form-action 'none'")
    parts = [
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">",
        f'<meta http-equiv="Content-Security-Policy" content="{csp}">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(p.title)}</title><style>{CSS}</style></head><body>",
        f"<h1>{esc(p.title)}</h1>",
        "<p>Generated by <code>reachcast report</code> from the pipeline's outputs; works offline "
        "(no network request). Where an input is missing the section says so.</p>",
    ]
    if inputs.problems:
        items = "".join(f"<li>{esc(x)}</li>" for x in inputs.problems)
        parts.append(f'<div class="problems"><strong>Unreadable inputs</strong><ul>{items}'
                     "</ul></div>")
    parts.append("<nav><ol>" + "".join(f'<li><a href="#{a}">{esc(h)}</a></li>'
                                       for a, h, _ in body) + "</ol></nav>")
    for anchor, heading, html in body:
        parts.append(f'<section id="{anchor}"><h2>{esc(heading)}</h2>\n{html}\n</section>\n')
    parts.append(f"<script>{SCRIPT}</script></body></html>\n")
    return "".join(parts)


def write_text_atomic(text: str, path: Path) -> None:
    """Write `text` to `path` through a temporary file and a rename (mode 0644)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_params(path: str | Path) -> ReportParams:
    """Load params.yaml `report` (every key optional, the section not)."""
    return load_section(ReportParams, "report", path)


PAGE = Path("reports/index.html")  # the DVC output (dvc.yaml's report stage)
COMPARE_PAGE = Path("reports/compare/index.html")  # --against's page: no DVC output


def default_output(root: Path, against: str | None) -> Path:
    """Return where the page goes without -o: the stage's output, or beside it for --against.

    A page compared against another revision is not what the stage's inputs decide, so it is
    written outside DVC's outputs: `dvc status` stays clean after `reachcast report --against`.
    """
    return root / (COMPARE_PAGE if against else PAGE)


def run(args: argparse.Namespace) -> int:
    """Gather the inputs under --root and write the page."""
    p = load_params(args.params)
    root = args.root.resolve()
    inputs = gather(root, against=args.against)
    out = args.output or default_output(root, args.against)
    if args.against and args.output is None:
        # a comparison is no DVC output: kept out of git too, so `git status` stays clean
        write_text_atomic("*\n", out.parent / ".gitignore")
    inputs.problems += rsp.write_pages(root, out.parent / "sessions", write_text_atomic)
    write_text_atomic(render(inputs, p), out)
    for problem in inputs.problems:
        print(f"warning: {problem}", file=sys.stderr)
    print(f"report: wrote {out} ({len(inputs.metrics)} model metrics, "
          f"{len(inputs.manifests)} sessions)", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Run as `python -m stages.pipeline.report` (the DVC stage; `reachcast report` is the same)."""
    from stages.cli import stage_main

    return stage_main(sys.modules[__name__], "python -m stages.pipeline.report", argv)


if __name__ == "__main__":
    raise SystemExit(main())
