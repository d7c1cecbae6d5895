"""Evaluation: the study's metrics and rollouts of trained policies."""

from jedp.evaluate.metrics import Episode, per_branch, per_target, summarize

__all__ = ["Episode", "per_branch", "per_target", "summarize"]
