"""Check a study report as a reader's browser shows it: every image and link ``report.html`` references
exists, and headless Chromium renders the page to a non-blank screenshot.

    python scripts/check_report_page.py REPORT_DIR [--screenshot OUT.png] [--no-browser]

Exit 0 when the page is whole; 1 with one line per problem otherwise. ``.ci/run`` runs it on a smoke report;
``tests/test_report.py`` runs the link check (``missing_targets``) without the browser.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlparse


class _Targets(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.targets: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if value and ((tag == "img" and name == "src") or (tag == "a" and name == "href")):
                self.targets.append(value)


def missing_targets(html: Path) -> list[str]:
    """The local files ``html`` references (images, links) that do not exist beside it."""
    parser = _Targets()
    parser.feed(html.read_text())
    missing = []
    for target in parser.targets:
        url = urlparse(target)
        if url.scheme or target.startswith("#"):
            continue  # web links and anchors are not files
        if not (html.parent / unquote(url.path)).exists():
            missing.append(target)
    return missing


def screenshot(html: Path, out: Path) -> str | None:
    """Render ``html`` with headless Chromium into ``out``; None when it worked, else why not."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        return "no chromium on PATH (Debian: apt-get install chromium)"
    cmd = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--window-size=1280,1600"]
    proc = subprocess.run([*cmd, f"--screenshot={out}", html.resolve().as_uri()], capture_output=True, timeout=120)
    if not out.exists():
        return f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr.decode()[-300:]}"
    return None


def blank(png: Path) -> bool:
    """Whether a screenshot is one flat colour (a page that failed to render)."""
    import matplotlib.image as mpimg

    pixels = mpimg.imread(png)
    return float(pixels[..., :3].std()) < 1e-3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("report_dir", type=Path)
    ap.add_argument("--screenshot", type=Path, default=None, help="where to keep the screenshot (default: a temp file)")
    ap.add_argument("--no-browser", action="store_true", help="check the references only")
    args = ap.parse_args(argv)
    html = args.report_dir / "report.html"
    if not html.is_file():
        print(f"{html}: does not exist", file=sys.stderr)
        return 1
    problems = [f"{html}: references {t}, which does not exist" for t in missing_targets(html)]
    if not args.no_browser:
        with tempfile.TemporaryDirectory() as tmp:
            png = args.screenshot or Path(tmp) / "report.png"
            why = screenshot(html, png)
            if why is not None:
                problems.append(f"{html}: {why}")
            elif blank(png):
                problems.append(f"{html}: the browser rendered a blank page ({png})")
            else:
                print(f"{html}: rendered by headless Chromium, not blank ({png.stat().st_size:,} bytes)")
    for p in problems:
        print(p, file=sys.stderr)
    if not problems:
        print(f"{html}: every image and link it references exists")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
