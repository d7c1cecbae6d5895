"""The numbers a study report is built from, read from the study's results and its run folders."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from jedp.runs import read_episodes
from jedp.runs.convergence import detect_convergence, smooth


def methods_in(results: dict) -> tuple[str, ...]:
    """The methods the study ran, in its order."""
    return tuple(results["seeds"][0]["table1"])


def curve(run_dir: str, key: str = "reward") -> tuple[np.ndarray, np.ndarray]:
    """(steps, values of ``key``) of a run's episodes."""
    rows = read_episodes(Path(run_dir) / "episodes.csv")
    return np.array([r["step"] for r in rows]), np.array([r[key] for r in rows])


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
    return {m: v["finetuned"] for m, v in s["vessel"].items()}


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

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods in the results, in the study's order."""
        return tuple(self.runs)

    @property
    def conditions(self) -> tuple[str, ...]:
        """The Table II condition keys in the results."""
        return tuple(self.seeds[0]["table2"])

    @classmethod
    def from_results(cls, results: dict) -> StudyData:
        seeds, methods = results["seeds"], methods_in(results)
        runs = {m: [s["runs"][m] for s in seeds] for m in methods}
        vruns = {m: [s["runs"][f"vessel_{m}"] for s in seeds] for m in methods}
        conv = {m: [converged_at(r) for r in runs[m]] for m in methods}
        ratio = []
        if "ppo" in conv and "jedp" in conv:
            ratio = [(cp / cj) if cp and cj else float("nan") for cp, cj in zip(conv["ppo"], conv["jedp"], strict=True)]
        return cls(
            seeds=seeds,
            runs=runs,
            vessel_runs=vruns,
            conv=conv,
            ns_after={m: [ns_after(r, c) for r, c in zip(runs[m], conv[m], strict=True)] for m in methods},
            ratio=ratio,
            best_len={m: [best_episode_length(r) for r in vruns[m]] for m in methods},
            zero_shot={m: [s["vessel"][m]["zero_shot"]["SR"] for s in seeds] for m in methods},
            finetuned={m: [s["vessel"][m]["finetuned"]["SR"] for s in seeds] for m in methods},
        )

    def metric(self, getter, m: str, k: str) -> list[float]:
        """Metric ``k`` of method ``m`` in the evaluation ``getter(seed_result)``, one value per seed."""
        # Results written before a metric existed (TL_decision, distinct episodes) read as n/a.
        key = "distinct_episodes" if k == "distinct" else k
        return [getter(s)[m].get(key, float("nan")) for s in self.seeds]

    def diffs(self, getter, k: str, a: str = "jedp", b: str = "ppo") -> list[float]:
        """Method ``a`` minus method ``b`` for metric ``k``, per seed."""
        return [x - y for x, y in zip(self.metric(getter, a, k), self.metric(getter, b, k), strict=True)]

    def branch_sr(self, m: str, which: str, branch: str) -> list[float]:
        """SR on one vessel branch (``which``: zero_shot or finetuned), per seed."""
        out = []
        for s in self.seeds:
            per_branch = s["vessel"][m][f"{which}_branch"]
            out.append(per_branch[branch]["SR"] if per_branch else float("nan"))
        return out
