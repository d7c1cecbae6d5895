"""``rerender(folder)``: a stored study folder's report rendered again from what the folder keeps.

A committed report (``docs/quick_report_v1``) holds ``results.json`` (written by ``write_report``, with the
per-seed results inside), ``evals/`` and, where they were kept, the run folders' episode logs. When the
report code changes (new statistics, new tables), this renders ``report.md``, ``report.html`` and the
figures again without training or evaluating anything, so the numbers stay those of the study:

- run folders are looked up in ``FOLDER/runs/`` (``results.json`` keeps the study's own paths, e.g.
  ``reports/quick_v1/runs/...``); where none is kept, the training numbers stored in ``results.json``
  stand in, and the training figures are left as they are;
- metrics that results written by older code lack (``RECOMPUTED``: AE over successful episodes) are
  computed from the matching ``evals/*.json`` (same method or controller, same overall metrics) and its
  stored episodes, by the code that computes them today (``jedp.evaluate.metrics.summarize``);
- settings older results lack (methods, env ids, conditions) come from the evaluations and from
  ``jedp.study.conditions``, the definitions the study used;
- a "Revised" note at the top says which verdicts moved from the original render (``jedp.report.revision``).

``results.json``, ``state.json``, ``evals/`` and ``runs/`` are only read; the videos are the original ones.
Run it as ``python -m jedp.report.rerender_study FOLDER [FOLDER ...]`` or ``jedp.report.rerender(folder)``.
"""

from __future__ import annotations

import copy
import json
import sys
from pathlib import Path
from typing import Any

from jedp.evaluate.metrics import Episode, summarize
from jedp.report.study_data import has_episodes, methods_in
from jedp.report.study_report import render
from jedp.runs.folder import read_json


def _load_evals(folder: Path) -> list[dict[str, Any]]:
    return [read_json(p, "evaluation") for p in sorted(folder.glob("*.json"))] if folder.is_dir() else []


def _key(metrics: dict) -> str:
    """The overall metrics as comparable text (NaN included), per-target metrics left out."""
    return json.dumps({k: v for k, v in metrics.items() if k != "per_target"}, sort_keys=True)


def _match(metrics: dict, method: str, evals: list[dict]) -> dict | None:
    """The evaluation these metrics came from: same method (or controller) and same overall metrics, and
    unambiguous."""
    found = [
        e for e in evals if method in (e.get("method"), e.get("controller")) and _key(e["overall"]) == _key(metrics)
    ]
    per_target = {json.dumps(e.get("per_target"), sort_keys=True) for e in found}
    return found[0] if found and len(per_target) == 1 else None


#: Metrics newer than some stored results whose inputs (success, final error) every stored episode holds;
#: others (distinct episodes, TL per decision) need fields older episodes lack, and stay n/a there.
RECOMPUTED = ("AE_success",)


def _recomputed(ev: dict) -> dict:
    """``RECOMPUTED`` metrics from an evaluation's stored episodes, by today's code (none without episodes)."""
    episodes = [
        Episode(e["target_index"], e["success"], e["final_error_mm"], e["steps"], e["path_mm"])
        for e in ev.get("episodes", [])
    ]
    return {k: v for k, v in summarize(episodes).items() if k in RECOMPUTED} if episodes else {}


def _local_run(path: str, folder: Path) -> str:
    """The run folder as kept in ``FOLDER/runs`` (the study's own path where that is still there)."""
    local = folder / "runs" / Path(path).name
    return str(local) if local.exists() or not Path(path).exists() else path


def _localize(results: dict, folder: Path, evals: list[dict]) -> tuple[dict, dict[str, str]]:
    """``results`` with local run folders and the ``RECOMPUTED`` metrics; also the env id of each evaluation kind."""
    results = copy.deepcopy(results)
    envs: dict[str, str] = {}
    for seed in results["seeds"]:
        seed["runs"] = {k: _local_run(r, folder) for k, r in seed["runs"].items()}
        entries = [("train", m, seed["table1"]) for m in seed["table1"]]
        entries += [("train", m, per) for per in seed["table2"].values() for m in per]
        entries += [
            ("transfer", m, {m: v[w]}) for m, v in seed["vessel"].items() for w in ("zero_shot", "finetuned") if w in v
        ]
        for kind, m, per in entries:
            ev = _match(per[m], m, evals)
            if ev is None:
                continue
            envs.setdefault(kind, ev["env_id"])
            for k, v in _recomputed(ev).items():
                per[m].setdefault(k, v)
    return results, envs


def _complete_info(info: dict, results: dict, envs: dict[str, str], figures: bool) -> dict:
    """The stored info, with what older studies did not record filled in, and a note that this is a re-render."""
    info = dict(info)
    info.setdefault("methods", list(methods_in(results)))
    if "train" in envs:
        info.setdefault("train_env", envs["train"])
    if "transfer" in envs:
        info.setdefault("transfer_env", envs["transfer"])
    if "conditions" not in info:
        from jedp.study.conditions import TABLE1, TABLE2  # the study's own definitions of its conditions

        keys = set(results["seeds"][0]["table2"])
        info["conditions"] = {"table1": TABLE1.to_dict(), "table2": [c.to_dict() for c in TABLE2 if c.key in keys]}
    note = (
        "Re-rendered by `jedp.report.rerender` from this folder's stored "
        + ("`results.json`, `evals/` and run folders' episode logs" if figures else "`results.json` and `evals/`")
        + ": nothing was retrained or re-evaluated, and the videos are the original run's."
    )
    if not figures:
        note += (
            " The run folders' episode logs were not kept, so the training numbers are those stored in "
            "`results.json` and the figures are the original render's."
        )
    info["rerendered"] = note
    return info


def stored_results(folder: Path) -> tuple[dict, dict, dict[str, str]]:
    """A stored study folder's ``results.json``, its per-seed results with local run folders and recomputed
    metrics, and the env id of each evaluation kind (what ``rerender`` and the GIF re-recording read)."""
    stored = read_json(folder / "results.json", "study results")
    results, envs = _localize({"seeds": stored["seeds"]}, folder, _load_evals(folder / "evals"))
    return stored, results, envs


def rerender(folder: str | Path, *, figures: bool | None = None) -> Path:
    """Render ``folder``'s report.md, report.html and figures again from its stored results; returns report.md.

    ``figures``: redraw the figures (default: where every run folder still holds its episode log).
    """
    folder = Path(folder)
    stored, results, envs = stored_results(folder)
    runs = [r for s in results["seeds"] for r in s["runs"].values()]
    if figures is None:
        figures = all(has_episodes(r) for r in runs)
    info = _complete_info(stored["info"], results, envs, figures)
    render(folder, results, info, stored.get("videos", []), stored=stored, figures=figures)
    return folder / "report.md"


def main(argv: list[str] | None = None) -> int:
    for folder in argv if argv is not None else sys.argv[1:]:
        print(rerender(folder))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
