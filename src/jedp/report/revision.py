"""The "Revised" note of a re-rendered report: which verdicts moved from the original render, and why.

A re-render never rewrites ``results.json``, so its ``claims`` and ``comparisons`` are the original
render's; this sets them beside the new ones. Claims are matched by their text before the first " ("
(a claim's wording of what it measures may have been made more precise since).
"""

from __future__ import annotations

from jedp.report.claims import Claim, Comparison


def _key(claim: str) -> str:
    return claim.split(" (", 1)[0]


def _word(verdict: str) -> str:
    return verdict.split(" (", 1)[0]


def _spans_zero(tested: str) -> bool | None:
    """Whether the interval in a "name: m [lo, hi] ..." cell contains 0 (None without an interval)."""
    if "[" not in tested:
        return None
    lo, hi = (float(x) for x in tested.split("[", 1)[1].split("]", 1)[0].split(","))
    return lo <= 0 <= hi


def _interval(tested: str | None) -> str:
    """The "name: m [lo, hi]" part of a tested cell, without the per-seed values ("" without one)."""
    return "" if not tested or "[" not in tested else tested.split("]", 1)[0] + "]"


def revised_note(stored: dict, claims: list[Claim], comparisons: list[Comparison]) -> str | None:
    """Markdown for the top of the report, or None where the stored results hold no earlier verdicts."""
    old = {_key(c["claim"]): c["verdict"] for c in stored.get("claims", [])}
    old_tested = {_key(k): v for k, v in stored.get("claims_tested", {}).items()}
    if not old:
        return None
    lines = [
        "**Revised.** This report was re-rendered from its stored evaluations with the statistics that treat the "
        "seed as the unit (see the method paragraph below). The original render resampled seeds within each "
        "target, which builds pseudo-seeds out of several policies and made its intervals too narrow, and it "
        "gave a verdict wherever a 95 % interval excluded zero. Now intervals are over per-seed values, every "
        "claim has an exact sign-flip test, the primary claims are Holm-adjusted and every other row is "
        "exploratory. Convergence is read from the training SR with a plateau rule (the original took each "
        'run\'s episode-reward plateau from its own last 10 %, so every run "converged"), navigation steps '
        "after convergence from the last 20 % of training, and the Table I error claim uses AE over "
        "successful episodes, which is what the paper's AE must be. Claims before -> now, with the interval "
        "each verdict read:",
        "",
    ]
    for c in claims:
        before, was = old.get(_key(c.claim)), _interval(old_tested.get(_key(c.claim)))
        before_text = "new row" if before is None else f"**{before}**" + (f" ({was})" if was else "")
        now_text = f" ({_interval(c.tested)})" if _interval(c.tested) else ""
        lines.append(f"- {c.claim}: {before_text} -> **{c.verdict}**{now_text}.")
    moved = []
    now = {(c.evaluation, c.method): c for c in comparisons}
    for c in stored.get("comparisons", []):
        new = now.get((c["evaluation"], c["method"]))
        if new is None:
            continue
        for metric, verdict_key, diff_key in (("SR", "sr_verdict", "sr_diff"), ("AE", "ae_verdict", "ae_diff")):
            if _word(c[verdict_key]) in ("supported", "contradicted") and _spans_zero(getattr(new, diff_key)):
                moved.append(f"{c['evaluation']} vs {c['method']}, {metric} (was **{_word(c[verdict_key])}**)")
    if moved:
        lines += [
            "",
            "Comparisons that had a verdict and whose interval over seeds now spans 0: " + "; ".join(moved) + ".",
        ]
    return "\n".join(lines)
