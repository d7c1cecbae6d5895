"""The study behind ``jedp reproduce``: budgets, conditions, the grid of stages, executors, resume state.

- ``budgets``: step counts per budget (``Budget``, ``BUDGETS``);
- ``config``: ``StudyConfig`` (budget, seeds, methods, training and transfer env ids);
- ``conditions``: Table I and Table II, each defined once;
- ``stages`` / ``grid``: a ``Stage`` is one self-describing unit of work; ``build_grid`` lists them all;
- ``executor``: the ``Executor`` protocol and ``LocalExecutor`` (in order, in-process);
- ``ray_executor``: ``RayExecutor``, every stage a Ray task, artifacts shipped to and from the driver (Ray
  itself is imported only when one is made: the ``jedp[ray]`` extra);
- ``runner``: ``StageRunner`` trains and evaluates one stage, reusing finished work (``state``);
- ``results``: stage outputs into the results the report reads;
- ``run``: ``study_session`` / ``run_study`` tie them together;
- ``status``: where a folder's stages stand, read only (``jedp status``).

This package never imports ``jedp.report``: the CLI runs the study, then writes the report.
"""

from jedp.study.budgets import ANATOMY_BUDGETS, BUDGETS, Budget, study_budget
from jedp.study.conditions import TABLE1, TABLE2, Condition
from jedp.study.config import ANATOMY_SETS, TRAIN_ENV, TRANSFER_ENV, V0_ENVS, V1_ENVS, V2_ENVS, StudyConfig
from jedp.study.executor import Executor, LocalExecutor, dependency_order
from jedp.study.grid import build_grid, steps_trained
from jedp.study.progress import KILL_AT_STEP_ENV, KILL_SIGNAL_ENV, KILL_WORKER_ENV, Progress
from jedp.study.ray_executor import RayExecutor
from jedp.study.results import collect_results
from jedp.study.run import run_study, study_info, study_session
from jedp.study.stages import EVALUATE, FINETUNE, KINDS, TRAIN, Stage
from jedp.study.state import Study

__all__ = [
    "ANATOMY_BUDGETS",
    "ANATOMY_SETS",
    "BUDGETS",
    "EVALUATE",
    "FINETUNE",
    "KILL_AT_STEP_ENV",
    "KILL_SIGNAL_ENV",
    "KILL_WORKER_ENV",
    "KINDS",
    "TABLE1",
    "TABLE2",
    "TRAIN",
    "TRAIN_ENV",
    "TRANSFER_ENV",
    "V0_ENVS",
    "V1_ENVS",
    "V2_ENVS",
    "Budget",
    "Condition",
    "Executor",
    "LocalExecutor",
    "Progress",
    "RayExecutor",
    "Stage",
    "Study",
    "StudyConfig",
    "build_grid",
    "collect_results",
    "dependency_order",
    "run_study",
    "steps_trained",
    "study_budget",
    "study_info",
    "study_session",
]
