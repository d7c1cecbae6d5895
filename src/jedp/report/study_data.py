"""The numbers a study report is built from, read from the study's results and its run folders."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jedp.methods import METHODS
from jedp.report.stats import Scores
from jedp.runs import read_episodes
from jedp.runs.convergence import smooth
from jedp.runs.learning import Learning, learning, tail_mean

Getter = Callable[[dict], dict]
"""One evaluation's metrics per method, from one seed's results (``table1``, ``table2(c)``, ...)."""


def methods_in(results: dict) -> tuple[str, ...]:
    """The methods the study trained, in its order."""
    first = results["seeds"][0]
    return tuple(m for m in first["table1"] if m in first["runs"])


def controllers_in(results: dict) -> tuple[str, ...]:
    """The non-learning controllers the study evaluated (rows without a training run), in its order."""
    first = results["seeds"][0]
    return tuple(m for m in first["table1"] if m not in first["runs"])


def label(name: str) -> str:
    """A row's name: the method's label from its registry entry, or the controller's registry name."""
    return METHODS[name].label if name in METHODS else f"controller `{name}`"


def curve(run_dir: str, key: str = "reward") -> tuple[np.ndarray, np.ndarray]:
    """(steps, values of ``key``) of a run's episodes."""
    rows = read_episodes(Path(run_dir) / "episodes.csv")
    return np.array([r["step"] for r in rows]), np.array([r[key] for r in rows])


def has_episodes(run_dir: str) -> bool:
    """Whether the run folder still holds its episode log (committed reports keep it; /tmp ones may not)."""
    return (Path(run_dir) / "episodes.csv").exists()


def run_learning(run_dir: str) -> Learning | None:
    """The run's plateau, threshold and convergence steps on its training SR (``jedp.runs.learning``)."""
    steps, success = curve(run_dir, "success")
    return learning(steps, success)


def ns_last(run_dir: str) -> float:
    """Navigation steps at the end of training: the mean length of the successful episodes in the last
    20 % of the steps (the window the plateau rule looks at)."""
    rows = read_episodes(Path(run_dir) / "episodes.csv")
    steps = np.array([r["step"] for r in rows], float)
    lengths = np.array([r["length"] for r in rows], float)
    return tail_mean(steps, lengths, np.array([r["success"] > 0 for r in rows], bool))


def best_episode_length(run: str) -> float:
    """Smallest smoothed episode length of a run."""
    _, lengths = curve(run, "length")
    if len(lengths) == 0:
        return float("nan")
    return float(smooth(lengths, max(10, len(lengths) // 20)).min())


# Getters of one evaluation's metrics per method, from one seed's results.
def table1(s: dict) -> dict:
    return s["table1"]


def table2(condition: str):
    return lambda s: s["table2"][condition]


def vessel_zero_shot(s: dict) -> dict:
    return {m: v["zero_shot"] for m, v in s["vessel"].items()}


def vessel_finetuned(s: dict) -> dict:
    return {m: v["finetuned"] for m, v in s["vessel"].items() if "finetuned" in v}


FINETUNED_ONLY = ("vessel fine-tuned",)
"""Evaluations of trained methods only: a controller has nothing to fine-tune."""


@dataclass
class StudyData:
    """The per-seed numbers the report is built from, gathered once from ``results``."""

    seeds: list[dict]
    """One seed's results each (``jedp.study.collect_results``)."""
    runs: dict[str, list[str]]
    """Training-anatomy run folders per method (one per seed)."""
    vessel_runs: dict[str, list[str]]
    """Transfer-anatomy fine-tuning run folders per method."""
    learning: dict[str, list[Learning | None]]
    """Plateau, threshold and convergence steps of each training run's SR (None: no episode log kept)."""
    ns_after: dict[str, list[float]]
    """Navigation steps at the end of training (successful episodes, last 20 % of the steps) per method."""
    best_len: dict[str, list[float]]
    """Best average episode length during fine-tuning per method."""
    zero_shot: dict[str, list[float]]
    """Transfer zero-shot SR per method."""
    finetuned: dict[str, list[float]]
    """Transfer fine-tuned SR per method."""
    controllers: tuple[str, ...] = ()
    """Non-learning controllers evaluated beside the methods (Table I, II, transfer zero-shot; no runs)."""

    @property
    def n_seeds(self) -> int:
        """Seeds in the results."""
        return len(self.seeds)

    @property
    def methods(self) -> tuple[str, ...]:
        """The trained methods in the results, in the study's order."""
        return tuple(self.runs)

    @property
    def evaluated(self) -> tuple[str, ...]:
        """Every row of the evaluation tables: the methods, then the controllers."""
        return (*self.methods, *self.controllers)

    @property
    def conditions(self) -> tuple[str, ...]:
        """The Table II condition keys in the results."""
        return tuple(self.seeds[0]["table2"])

    @property
    def conv(self) -> dict[str, list[int | None]]:
        """Steps to convergence (SR plateau, ``jedp.runs.learning``) per method; None: not at plateau."""
        return {m: [lr.converged_at if lr else None for lr in runs] for m, runs in self.learning.items()}

    def at_plateau(self, methods: tuple[str, ...]) -> bool:
        """Whether every run of ``methods`` is at plateau (a run without an episode log is not)."""
        return all(lr is not None and lr.at_plateau for m in methods for lr in self.learning[m])

    @classmethod
    def from_results(cls, results: dict, stored: dict[str, Any] | None = None) -> StudyData:
        """The numbers of ``results``; training numbers come from the run folders' ``episodes.csv``.

        ``stored``: an earlier report's ``results.json``, whose best fine-tuning episode lengths stand in
        for run folders that were not kept. The plateau and navigation-step numbers are computed from
        episode logs only (older reports stored numbers of another definition): n/a without them.
        """
        seeds, methods, controllers = results["seeds"], methods_in(results), controllers_in(results)
        runs = {m: [s["runs"][m] for s in seeds] for m in methods}
        vruns = {m: [s["runs"][f"vessel_{m}"] for s in seeds] for m in methods}

        def per_run(folders: list[str], compute: Callable[[str], Any], missing: Any, old: list | None = None) -> list:
            return [
                compute(r) if has_episodes(r) else missing if old is None else old[i] for i, r in enumerate(folders)
            ]

        stored_len = (stored or {}).get("best_episode_length_vessel", {})
        return cls(
            seeds=seeds,
            runs=runs,
            vessel_runs=vruns,
            learning={m: per_run(runs[m], run_learning, None) for m in methods},
            ns_after={m: per_run(runs[m], ns_last, float("nan")) for m in methods},
            best_len={m: per_run(vruns[m], best_episode_length, float("nan"), stored_len.get(m)) for m in methods},
            zero_shot={m: [s["vessel"][m]["zero_shot"]["SR"] for s in seeds] for m in methods},
            finetuned={m: [s["vessel"][m]["finetuned"]["SR"] for s in seeds] for m in methods},
            controllers=controllers,
        )

    def evaluations(self) -> list[tuple[str, Getter]]:
        """Every evaluation of the study, named as in the claims: Table I, each Table II condition, vessel.

        Controllers take part in all but ``vessel fine-tuned`` (``FINETUNED_ONLY``: they are not trained)."""
        return [
            ("Table I", table1),
            *((f"Table II {c}", table2(c)) for c in self.conditions),
            ("vessel zero-shot", vessel_zero_shot),
            ("vessel fine-tuned", vessel_finetuned),
        ]

    def rows_of(self, evaluation: str) -> tuple[str, ...]:
        """The methods and controllers with results in ``evaluation`` (a name from ``evaluations``)."""
        return self.methods if evaluation in FINETUNED_ONLY else self.evaluated

    def scores(self, getter: Getter, m: str, k: str) -> Scores:
        """Metric ``k`` of method ``m``, one value per seed (the evaluation's episode-weighted value)."""
        return Scores.per_seed(self.metric(getter, m, k))

    def diff_scores(self, getter: Getter, k: str, a: str = "jedp", b: str = "ppo") -> Scores:
        """Method ``a`` minus method ``b`` for metric ``k``, paired by seed."""
        return self.scores(getter, a, k) - self.scores(getter, b, k)

    def pooled_table2(self, m: str, k: str) -> Scores:
        """Metric ``k`` of ``m`` pooled over the Table II conditions: per seed, the mean over the conditions."""
        per_condition = np.array([self.metric(table2(c), m, k) for c in self.conditions], float)
        return Scores.per_seed(per_condition.mean(axis=0) if len(per_condition) else [])

    def metric(self, getter, m: str, k: str) -> list[float]:
        """Metric ``k`` of method ``m`` in the evaluation ``getter(seed_result)``, one value per seed."""
        # Results written before a metric existed (TL_decision, distinct episodes, AE_success) read as n/a.
        key = "distinct_episodes" if k == "distinct" else k
        return [getter(s)[m].get(key, float("nan")) for s in self.seeds]

    def branch_sr(self, m: str, which: str, branch: str) -> list[float]:
        """SR on one vessel branch (``which``: zero_shot or finetuned), per seed."""
        out = []
        for s in self.seeds:
            per_branch = s["vessel"][m][f"{which}_branch"]
            out.append(per_branch[branch]["SR"] if per_branch else float("nan"))
        return out
