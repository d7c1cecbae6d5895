"""Reporting: reads a finished study's results and renders figures, tables, claims, Markdown, HTML, videos.

- ``figures``: generic plot helpers (rollout pictures, rate axes, bar labels);
- ``stats``: bootstrap CIs over seeds, table cells, claim verdicts;
- ``paper``: the paper's numbers (``jedp/data/paper_values.json``) and their text;
- ``study_data``: the per-seed numbers of a study, gathered from its results and run folders;
- ``study_figures`` / ``claims`` / ``markdown`` / ``html_page`` / ``videos``: one output each;
- ``study_report``: ``write_report``, all of them into the report folder.

Nothing here trains or evaluates: ``jedp.study`` runs the study, and the CLI hands its results here.
"""
