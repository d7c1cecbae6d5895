"""Record a stored study folder's GIFs again (e.g. after a camera change), from the seed-0 models it keeps.

    python scripts/rerecord_videos.py docs/study_v1 [docs/quick_report_v1 ...]

The GIFs are the ones ``jedp reproduce`` writes (``jedp.report.videos.record_videos``: one episode of each
method's seed-0 policy on target 0 of targetlist_B, in the training and the transfer anatomy), at the
folder's own budget's length and size; nothing else in the folder changes.
"""

from __future__ import annotations

import sys
from pathlib import Path

from jedp.report.rerender_study import stored_results
from jedp.report.videos import record_videos
from jedp.study.budgets import BUDGETS


def main(argv: list[str] | None = None) -> int:
    for folder in map(Path, argv if argv is not None else sys.argv[1:]):
        stored, results, _ = stored_results(folder)
        budget = BUDGETS[stored["info"]["budget"]]
        made = record_videos(folder, results, stored["info"], budget.video_steps, budget.video_size)
        print(f"{folder}: {', '.join(made)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
