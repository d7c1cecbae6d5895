"""The paper's numbers: loaded from ``jedp/data/paper_values.json`` and written out as the report's text.

No paper number is written anywhere else in the report: every claim's "paper" column and every "(paper
...)" note is formatted here from the JSON.
"""

from __future__ import annotations

import json
from importlib import resources
from typing import Any

from jedp.methods import get_method


def paper_values() -> dict[str, Any]:
    return json.loads((resources.files("jedp") / "data" / "paper_values.json").read_text())


def _millions(steps: float) -> str:
    return f"{steps / 1e6:g}M"


def convergence(p: dict) -> str:
    """Claim column: "<ratio>x (<JEDP>M vs <PPO>M steps)", the ratio as the paper states it."""
    c = p["convergence_steps"]
    return f"{c['ratio']:g}x ({_millions(c['jedp'])} vs {_millions(c['ppo'])} steps)"


def convergence_note(p: dict) -> str:
    """Training paragraph: "<PPO>M / <JEDP>M = <ratio>"."""
    c = p["convergence_steps"]
    return f"{_millions(c['ppo'])} / {_millions(c['jedp'])} = {c['ratio']:g}"


def ns_after(p: dict) -> str:
    """Claim column: "<JEDP> vs <PPO> (-<change> %)"; the paper's "fewer steps" percentage is PPO / JEDP - 1."""
    n = p["ns_after_convergence"]
    return f"{n['jedp']:g} vs {n['ppo']:g} ({-(n['ppo'] / n['jedp'] - 1) * 100:+.0f} %)"


def ns_after_note(p: dict) -> str:
    """Training paragraph: "<PPO> / <JEDP>"."""
    n = p["ns_after_convergence"]
    return f"{n['ppo']:g} / {n['jedp']:g}"


def table1(p: dict, metric: str, unit: str, fmt: str = "g", *, change: bool = False) -> str:
    """Claim column for one Table I metric: "<JEDP> vs <PPO> <unit>"; ``change`` adds "(+<JEDP / PPO - 1> %)"."""
    j, q = p["table1"]["jedp"][metric], p["table1"]["ppo"][metric]
    text = f"{j:{fmt}} vs {q:{fmt}} {unit}"
    return text + (f" ({(j / q - 1) * 100:+.1f} %)" if change else "")


def table2_sr(p: dict, condition: str) -> str:
    """Claim column for one Table II condition: "<JEDP SR> vs <PPO SR> %"."""
    t = p["table2"][condition]
    return f"{t['jedp']['SR']:g} vs {t['ppo']['SR']:g} %"


def zero_shot_gap(p: dict) -> str:
    """Claim column: the zero-shot SR gap, "+<gap> points"."""
    return f"{p['vessel']['zero_shot_sr_gap_jedp_minus_ppo']:+g} points"


def finetuned_sr(p: dict) -> str:
    """Claim column: "<JEDP SR> vs <PPO SR> %" after fine-tuning."""
    sr = p["vessel"]["finetuned_sr"]
    return f"{sr['jedp']:g} vs {sr['ppo']:g} %"


def best_length(p: dict) -> str:
    """Claim column: PPO-RL's best average episode length over JEDP-RL's, "+<excess> %"."""
    return f"{(p['vessel']['best_episode_length_ppo_over_jedp'] - 1) * 100:+.0f} %"


def _branches(p: dict, m: str) -> str:
    b = p["vessel"]["branch_sr"][m]
    return f"{b['upper']:g}/{b['lower']:g} %"


def branches(p: dict) -> str:
    """Claim column: "PPO <upper>/<lower> %, JEDP <upper>/<lower> %"."""
    return f"PPO {_branches(p, 'ppo')}, JEDP {_branches(p, 'jedp')}"


def vessel_note(p: dict) -> str:
    """The vessel section's paragraph of the paper's results."""
    ppo, jedp = get_method("ppo").label, get_method("jedp").label
    ratio = {m: f"{p['vessel']['branch_sr'][m]['ratio']:g}:1" for m in ("ppo", "jedp")}
    sr = p["vessel"]["finetuned_sr"]
    return (
        f"Paper: zero-shot {jedp} {zero_shot_gap(p)} over {ppo}; fine-tuned SR {sr['jedp']:g} % vs {sr['ppo']:g} %; "
        f"branches {ppo} {_branches(p, 'ppo')} ({ratio['ppo']}), {jedp} {_branches(p, 'jedp')} ({ratio['jedp']}); "
        f"best episode length {ppo} {best_length(p)}."
    )
