"""``write_report``: a finished study's results into ``report.md``, ``report.html``, ``results.json``,
figures and videos. It reads results and run folders only; ``jedp.study`` produced them.

``render`` is the part without videos and without ``results.json``: ``jedp.report.rerender`` calls it to
re-render a stored study folder from its results alone.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from jedp.report.claims import claims as make_claims
from jedp.report.claims import comparisons as make_comparisons
from jedp.report.html_page import write_html
from jedp.report.markdown import markdown
from jedp.report.paper import paper_values
from jedp.report.revision import revised_note
from jedp.report.study_data import StudyData
from jedp.report.study_figures import write_figures
from jedp.report.videos import record_videos

__all__ = ["render", "write_report"]


def write_report(out: Path, results: dict, info: dict, *, video_steps: int = 100, video_size=(360, 480)) -> Path:
    """Write report.md, report.html, results.json, the figures and the videos into ``out``.

    ``results`` and ``info`` are ``jedp.study.run_study``'s: per-seed numbers and run folders, and the
    study's settings (env ids, conditions, budget, machine).
    """
    out = Path(out)
    videos = record_videos(out, results, info, video_steps, video_size)
    summary = render(out, results, info, videos)
    (out / "results.json").write_text(json.dumps(summary, indent=1, default=float))
    return out / "report.md"


def render(
    out: Path, results: dict, info: dict, videos: list[str], *, stored: dict | None = None, figures: bool = True
) -> dict[str, Any]:
    """Figures (unless ``figures`` is False), report.md and report.html; returns the summary that
    ``results.json`` holds. ``stored``: an earlier ``results.json`` whose training numbers stand in
    for run folders that are gone (``StudyData.from_results``)."""
    out = Path(out)
    paper = paper_values()
    data = StudyData.from_results(results, stored)
    if figures:
        write_figures(out, data, paper)
    claims = make_claims(data, paper)
    comparisons = make_comparisons(data)
    note = revised_note(stored, claims, comparisons) if stored else None
    if note:
        info = {**info, "revised": note}
    md = markdown(out, data, paper, claims, videos, info, comparisons)
    (out / "report.md").write_text("\n".join(md))
    write_html(out, md)
    summary = {
        "info": info,
        # The claims keep their four keys (``tests/test_reproduce.py`` pins them); the tested difference
        # with its CI sits beside them, by claim.
        "claims": [{"claim": c.claim, "paper": c.paper, "ours": c.ours, "verdict": c.verdict} for c in claims],
        "claims_tested": {c.claim: c.tested for c in claims},
        "claims_primary": [c.claim for c in claims if c.primary],
        "comparisons": [c._asdict() for c in comparisons],
        "convergence_steps": data.conv,
        "learning": {m: [lr.to_dict() if lr else None for lr in runs] for m, runs in data.learning.items()},
        "ns_after_convergence": data.ns_after,
        "best_episode_length_vessel": data.best_len,
        "seeds": data.seeds,
        "videos": videos,
    }
    return summary
