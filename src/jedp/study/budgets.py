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

#: Budgets re-sized for a training anatomy, by its env id; a budget not named here is ``BUDGETS``'.
#: ``quick`` on v2: v2's episodes end at 72 decisions against v1's 150, so v2's quick trains on as many
#: full-length episodes as v1's: 80,000 x 72 / 150 = 38,400 steps, rounded up to whole rollouts of PPO's
#: 2 x 512 steps (38,912); fine-tuning 40,000 x 72 / 150 -> 19,456 (Vessel-v2 also ends at 72); checkpoints
#: every 10 rollouts; videos as long as an episode. The evaluation keeps the paper's 10,000-step sequence.
ANATOMY_BUDGETS: dict[str, dict[str, Budget]] = {
    "JEDP/Stomach-v2": {"quick": Budget(38_912, 19_456, 10_000, 10_240, 72, (360, 480))},
}


def study_budget(name: str, train_env: str) -> Budget:
    """The step counts of budget ``name`` for a study that trains in ``train_env``."""
    return ANATOMY_BUDGETS.get(train_env, {}).get(name, BUDGETS[name])
