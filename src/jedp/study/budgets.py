"""Study budgets: how many steps each stage of ``jedp reproduce`` runs."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Budget:
    """Step counts of one study budget."""

    train_steps: int
    """Environment steps of each training run in the training anatomy (paper: up to ~1.2M)."""
    finetune_steps: int
    """Environment steps of each fine-tuning run in the transfer anatomy."""
    eval_steps: int
    """Length of each evaluation's data-acquisition sequence (paper: 10,000)."""
    checkpoint_every: int
    """Environment steps between training checkpoints."""
    video_steps: int
    """Largest number of steps in each video episode."""
    video_size: tuple[int, int]
    """Video frame (height, width)."""


BUDGETS: dict[str, Budget] = {
    "smoke": Budget(2048, 1024, 300, 1024, 25, (240, 320)),
    "quick": Budget(80_000, 40_000, 10_000, 20_000, 100, (360, 480)),
    "paper": Budget(1_500_000, 300_000, 10_000, 50_000, 150, (480, 640)),
}
