"""Reporting: reads a finished study's results and renders figures, tables, claims, Markdown, HTML, videos.

- ``figures``: generic plot helpers (rollout pictures, rate axes, bar labels);
- ``stats``: statistics with the seed as the unit: t-intervals / whole-seed bootstraps, exact sign-flip tests,
  Holm over the primary claims, rliable's IQM and probability of improvement over seeds;
- ``revision``: a re-rendered report's note on which verdicts moved from its original render;
- ``paper``: the paper's numbers (``jedp/data/paper_values.json``) and their text;
- ``study_data``: the per-seed numbers of a study, gathered from its results and run folders;
- ``study_figures`` / ``claims`` / ``markdown`` / ``html_page`` / ``videos``: one output each;
- ``study_report``: ``write_report``, all of them into the report folder;
- ``rerender_study``: ``rerender(folder)``, a stored study folder's report rendered again from its results.

Nothing here trains or evaluates: ``jedp.study`` runs the study, and the CLI hands its results here.
"""

from __future__ import annotations

from typing import Any


def __getattr__(name: str) -> Any:
    """``jedp.report.rerender``, imported on first use: importing the package stays free of matplotlib."""
    if name == "rerender":
        from jedp.report.rerender_study import rerender

        return rerender
    raise AttributeError(f"module 'jedp.report' has no attribute {name!r}")
