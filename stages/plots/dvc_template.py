"""Build an offline `dvc plots show --html-template`: vega, vega-lite and vega-embed inlined.

DVC's default page loads these three scripts from a CDN and renders blank offline. A template
without the `{scripts}` placeholder gets no CDN tags; this one carries the same versions that
dvc-render 1.0.2 asks for, taken from the npm registry with `npm pack` and checked against the
registry's sha512 integrity before they are inlined (BSD-3-Clause; licences kept in the page).

    python -m stages.plots.dvc_template -o reports/plots_template.html [--from DIR]
    dvc plots show --html-template reports/plots_template.html
"""

from __future__ import annotations

import argparse
import base64
import hashlib
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

from stages.core.errors import ReachcastError

# (npm package, version, file in the package, npm dist.integrity)
PACKAGES = (
    ("vega", "5.20.2", "build/vega.min.js",
     "sha512-qmH7aD9GGPpssVdxL1xgcdxTbQzyRUeRR16Os385ymvQhiwCYQNA6"
     "+eXUPAZDTVLfk0RXu6Jzj6kUE5jQ80EVw=="),
    ("vega-lite", "5.2.0", "build/vega-lite.min.js",
     "sha512-Yxcg8MvYfxHcG6BbkaKT0oVCIMIcE19UvqIsEwBmyd/7h2nzW7oRn"
     "ID81T8UrY7hpDrIr6wa2JADOT2dhGNErw=="),
    ("vega-embed", "6.18.2", "build/vega-embed.min.js",
     "sha512-wcDyQPE4J5aiCDc3/suH5RQDvrKkjuLkhzUcbOLwEkNF8/+pp17tS"
     "0JghzEvAPNRg+5aG1/N2ydixq8Lk3dOlg=="),
)
# dvc-render replaces these with str.replace; a script holding one would be corrupted.
PLACEHOLDERS = ("{plot_divs}", "{scripts}", "{refresh_tag}")

# Inline scripts only, no request of any kind; vega compiles its expressions with Function().
CSP = ("default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; "
       "style-src 'unsafe-inline'; img-src data: blob:; base-uri 'none'; form-action 'none'")

STYLE = """body { font: 14px system-ui, sans-serif; margin: 16px; }
table { border-spacing: 15px; } .vega-embed { margin: 8px 0 24px; }
@media print { .vega-embed details, .vega-actions { display: none; } }"""


def tarball_name(package: str, version: str) -> str:
    """Return the file name `npm pack` gives a package."""
    return f"{package}-{version}.tgz"


def check_integrity(path: Path, integrity: str) -> None:
    """Raise unless the file's sha512 matches npm's dist.integrity string."""
    algo, _, want = integrity.partition("-")
    got = base64.b64encode(hashlib.new(algo, path.read_bytes()).digest()).decode()
    if got != want:
        raise ReachcastError(f"{path}: {algo} is {got}, expected {want} (wrong or tampered file)")


def npm_pack(dest: Path) -> None:
    """Download the three tarballs into `dest` with `npm pack` (the npm registry)."""
    specs = [f"{p}@{v}" for p, v, _, _ in PACKAGES]
    try:
        subprocess.run(["npm", "pack", *specs, "--pack-destination", str(dest), "--silent"],
                       check=True, capture_output=True, text=True, timeout=300)
    except FileNotFoundError as err:
        raise ReachcastError("npm not found: install Node.js, or pass --from DIR holding "
                             + ", ".join(tarball_name(p, v) for p, v, _, _ in PACKAGES)) from err
    except subprocess.CalledProcessError as err:
        raise ReachcastError(f"npm pack {' '.join(specs)} failed: {err.stderr.strip()}") from err


def read_member(tgz: Path, member: str) -> str:
    """Return one text file of an npm tarball (members live under package/)."""
    with tarfile.open(tgz, "r:gz") as tar:
        try:
            f = tar.extractfile(f"package/{member}")
        except KeyError as err:
            raise ReachcastError(f"{tgz}: no package/{member}") from err
        if f is None:
            raise ReachcastError(f"{tgz}: package/{member} is not a file")
        return f.read().decode("utf-8")


def build(folder: Path) -> str:
    """Return the template page from the verified tarballs in `folder`."""
    scripts, licences = [], []
    for package, version, member, integrity in PACKAGES:
        tgz = folder / tarball_name(package, version)
        if not tgz.exists():
            raise ReachcastError(f"{tgz}: missing (run without --from to fetch it with npm)")
        check_integrity(tgz, integrity)
        js = read_member(tgz, member)
        bad = [p for p in PLACEHOLDERS if p in js]
        if bad:
            raise ReachcastError(f"{tgz}:{member} contains {bad}, which dvc would replace")
        scripts.append(f"<script>/* {package} {version} ({member}) */\n"
                       + js.replace("</script", "<\\/script") + "\n</script>")
        licence = read_member(tgz, "LICENSE").replace("--", "- -")
        licences.append(f"<!-- {package} {version}, from npm; its LICENSE:\n{licence}\n-->")
    return "\n".join([
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f'<meta http-equiv="Content-Security-Policy" content="{CSP}">',
        "{refresh_tag}",
        "<title>reachcast: DVC plots (offline)</title>",
        *licences, *scripts,
        f"<style>{STYLE}</style>",
        "</head><body>",
        "<h1>reachcast: DVC plots</h1>",
        "{plot_divs}",
        "</body></html>",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    """Write the offline template."""
    parser = argparse.ArgumentParser(prog="python -m stages.plots.dvc_template",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("-o", "--output", type=Path, default=Path("reports/plots_template.html"))
    parser.add_argument("--from", dest="folder", type=Path, default=None,
                        help="folder holding the npm tarballs (default: fetch with npm pack)")
    args = parser.parse_args(argv)
    try:
        if args.folder is None:
            with tempfile.TemporaryDirectory() as tmp:
                npm_pack(Path(tmp))
                page = build(Path(tmp))
        else:
            page = build(args.folder)
    except ReachcastError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(page, encoding="utf-8")
    print(f"wrote {args.output} ({len(page.encode()) // 1024} KiB)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
