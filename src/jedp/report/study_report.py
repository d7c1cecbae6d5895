"""``write_report``: a finished study's results into ``report.md``, ``report.html``, ``results.json``,
figures and videos. It reads results and run folders only; ``jedp.study`` produced them."""

from __future__ import annotations

import json
from pathlib import Path

from jedp.report.claims import claims as make_claims
from jedp.report.html_page import write_html
from jedp.report.markdown import markdown
from jedp.report.paper import paper_values
from jedp.report.study_data import StudyData
from jedp.report.study_figures import write_figures
from jedp.report.videos import record_videos

# Older name and pyplot, kept for benchmarks/learning_check.py (``from jedp.report.study_report import ...``).
__all__ = ["write_report"]


def write_report(out: Path, results: dict, info: dict, *, video_steps: int = 100, video_size=(360, 480)) -> Path:
    """Write report.md, report.html, results.json, the figures and the videos into ``out``.

    ``results`` and ``info`` are ``jedp.study.run_study``'s: per-seed numbers and run folders, and the
    study's settings (env ids, conditions, budget, machine).
    """
    out = Path(out)
    paper = paper_values()
    data = StudyData.from_results(results)
    write_figures(out, data, paper)
    videos = record_videos(out, results, info, video_steps, video_size)
    claims = make_claims(data, paper)
    md = markdown(out, data, paper, claims, videos, info)
    (out / "report.md").write_text("\n".join(md))
    summary = {
        "info": info,
        "claims": [{"claim": c, "paper": p, "ours": o, "verdict": v} for c, p, o, v in claims],
        "convergence_steps": data.conv,
        "convergence_ratio_ppo_over_jedp": data.ratio,
        "ns_after_convergence": data.ns_after,
        "best_episode_length_vessel": data.best_len,
        "seeds": data.seeds,
        "videos": videos,
    }
    (out / "results.json").write_text(json.dumps(summary, indent=1, default=float))
    write_html(out, md)
    return out / "report.md"
