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
from jedp.runs.convergence import detect_convergence, smooth

Getter = Callable[[dict], dict]
"""One evaluation's metrics per method, from one seed's results (``table1``, ``table2(c)``, ...)."""

#: What each evaluation metric is a mean (or a count) over (``jedp.evaluate.metrics.summarize``): all
#: episodes, the successful ones, or a sum over targets. It fixes each target's weight in the overall value.
BASIS = {
    **dict.fromkeys(("SR", "AE", "NS_all", "TL_all", "TL_decision_all"), "all"),
    **dict.fromkeys(("NS", "TL", "TL_probe", "TL_decision"), "ok"),
    **dict.fromkeys(("episodes", "distinct_episodes", "unstable"), "sum"),
}


def target_parts(metrics: dict, key: str) -> tuple[np.ndarray, np.ndarray] | None:
    """Per target, the numerator and denominator of ``metrics[key]``: value = sum(num) / sum(den).

    The denominator is what the metric averages over at that target (its episodes, or its successful
    episodes; 1 / targets for a count), so the stratified bootstrap estimates the overall value itself.
    None where the results hold no per-target metrics or the parts do not add up to the overall value
    (results of older code); NaN parts where the overall value is NaN.
    """
    per_target, basis = metrics.get("per_target") or {}, BASIS.get(key)
    total = metrics.get(key, float("nan"))
    if not per_target or basis is None:
        return None
    rows = [per_target[t] for t in sorted(per_target, key=int)]
    x = np.array([r.get(key, float("nan")) for r in rows], float)
    episodes = np.array([r["episodes"] for r in rows], float)
    if basis == "sum":
        num, den = x, np.full(len(rows), 1.0 / len(rows))
    else:
        den = episodes if basis == "all" else np.round(np.array([r["SR"] for r in rows]) * episodes / 100.0)
        num = np.where(den > 0, den * np.nan_to_num(x), 0.0)
        num[(den > 0) & ~np.isfinite(x)] = float("nan")
    if not np.isfinite(total):
        return np.full(len(rows), float("nan")), den
    if den.sum() <= 0 or not np.isclose(num.sum() / den.sum(), total, rtol=1e-9, atol=1e-9):
        return None
    return num, den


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


def converged_at(run_dir: str) -> int | None:
    """Step at which the run's episode reward converged (``jedp.runs.convergence``), computed, not rewritten."""
    steps, rewards = curve(run_dir, "reward")
    return detect_convergence(steps, rewards).converged_at_step


def ns_after(run: str, step: int | None) -> float:
    """Mean episode length of the successful training episodes from ``step`` on."""
    if step is None:
        return float("nan")
    rows = read_episodes(Path(run) / "episodes.csv")
    ok = [r["length"] for r in rows if r["step"] >= step and r["success"] > 0]
    return float(np.mean(ok)) if ok else float("nan")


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
    conv: dict[str, list]
    """Steps to convergence (episode reward) per method."""
    ns_after: dict[str, list[float]]
    """Navigation steps after convergence per method."""
    ratio: list[float]
    """Convergence ratio PPO-RL / JEDP-RL per seed (empty unless both ran)."""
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
        """Seeds in the results (the IQM columns and the verdicts' n < 5 rule depend on it)."""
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

    @classmethod
    def from_results(cls, results: dict, stored: dict[str, Any] | None = None) -> StudyData:
        """The numbers of ``results``; training numbers come from the run folders' ``episodes.csv``.

        ``stored``: an earlier report's ``results.json``, whose training numbers stand in for run folders
        that were not kept (a re-rendered report whose episode logs are gone keeps its numbers).
        """
        seeds, methods, controllers = results["seeds"], methods_in(results), controllers_in(results)
        runs = {m: [s["runs"][m] for s in seeds] for m in methods}
        vruns = {m: [s["runs"][f"vessel_{m}"] for s in seeds] for m in methods}

        def per_run(name: str, m: str, folders: list[str], compute: Callable[[int, str], Any]) -> list:
            old = (stored or {}).get(name, {}).get(m)
            return [compute(i, r) if has_episodes(r) or old is None else old[i] for i, r in enumerate(folders)]

        conv = {m: per_run("convergence_steps", m, runs[m], lambda i, r: converged_at(r)) for m in methods}
        ratio = []
        if "ppo" in conv and "jedp" in conv:
            ratio = [(cp / cj) if cp and cj else float("nan") for cp, cj in zip(conv["ppo"], conv["jedp"], strict=True)]
        return cls(
            seeds=seeds,
            runs=runs,
            vessel_runs=vruns,
            conv=conv,
            ns_after={
                m: per_run("ns_after_convergence", m, runs[m], lambda i, r, m=m: ns_after(r, conv[m][i]))
                for m in methods
            },
            ratio=ratio,
            best_len={
                m: per_run("best_episode_length_vessel", m, vruns[m], lambda i, r: best_episode_length(r))
                for m in methods
            },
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
        """Metric ``k`` of method ``m`` per seed, stratified by target where every seed's targets add up."""
        totals = np.array(self.metric(getter, m, k), float)
        key = "distinct_episodes" if k == "distinct" else k
        parts = [target_parts(getter(s)[m], key) for s in self.seeds]
        if parts and all(x is not None for x in parts) and len({len(x[0]) for x in parts}) == 1:
            return Scores.by_target(np.array([x[0] for x in parts]), np.array([x[1] for x in parts]), totals)
        return Scores.per_seed(totals)

    def diff_scores(self, getter: Getter, k: str, a: str = "jedp", b: str = "ppo") -> Scores:
        """Method ``a`` minus method ``b`` for metric ``k``, paired by seed (stratified by target where both are)."""
        return self.scores(getter, a, k) - self.scores(getter, b, k)

    def target_scores(self, getter: Getter, m: str, k: str) -> np.ndarray:
        """Metric ``k`` per seed (rows) and target (columns), as rliable takes them for IQM and P(X > Y).

        One column of per-seed values where the results hold no per-target metrics.
        """
        rows = []
        for s in self.seeds:
            per_target = getter(s)[m].get("per_target") or {}
            rows.append([per_target[t].get(k, float("nan")) for t in sorted(per_target, key=int)])
        if rows and rows[0] and len({len(r) for r in rows}) == 1:
            return np.array(rows, float)
        return np.array(self.metric(getter, m, k), float)[:, None]

    @property
    def stratified(self) -> bool:
        """Whether every evaluation's SR is stratified by target (what the report's header says)."""
        return all(self.scores(g, m, "SR").stratified for _, g in self.evaluations() for m in self.methods)

    def metric(self, getter, m: str, k: str) -> list[float]:
        """Metric ``k`` of method ``m`` in the evaluation ``getter(seed_result)``, one value per seed."""
        # Results written before a metric existed (TL_decision, distinct episodes) read as n/a.
        key = "distinct_episodes" if k == "distinct" else k
        return [getter(s)[m].get(key, float("nan")) for s in self.seeds]

    def branch_sr(self, m: str, which: str, branch: str) -> list[float]:
        """SR on one vessel branch (``which``: zero_shot or finetuned), per seed."""
        out = []
        for s in self.seeds:
            per_branch = s["vessel"][m][f"{which}_branch"]
            out.append(per_branch[branch]["SR"] if per_branch else float("nan"))
        return out
