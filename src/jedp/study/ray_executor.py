"""``RayExecutor``: the study's stages as Ray tasks, on one machine or a cluster with no shared filesystem.

Every stage is a Ray task that declares its CPUs (a training or fine-tune: its pinned ``n_envs``, capped at
the largest node's CPUs so a small machine still runs it; an evaluation: 1). A stage is submitted once
the stages it depends on are done and the cluster has CPUs for it, so independent stages run side by side.
Ready stages start longest remaining chain first (``critical_path``): trainings before the evaluations
nothing waits on, which fill the CPUs the chains leave idle.

Artifacts travel by value, never through a shared path:

- a task runs its stage with an ordinary ``StageRunner`` in a temporary folder of its worker, so a stage
  does exactly what it does under ``LocalExecutor`` (same seeds, same ``n_envs``, nothing taken from the
  worker's core count or working directory);
- a stage that needs a run folder (an evaluation, a fine-tune) gets that folder's files (``RunFiles``,
  without checkpoints and TensorBoard logs) from the driver through the object store;
- the task streams back ``("steps", n)`` for the driver's progress bar, a ``("run", RunFiles)`` snapshot of
  its run folder whenever a new checkpoint appears, ``("cost", ...)``: the stage's wall and CPU seconds
  measured on the worker (``jedp.study.cost``), and finally ``("result", ...)``: the finished run folder's
  files or the evaluation's JSON;
- the driver writes them under ``DIR/runs`` and ``DIR/evals`` exactly as the local executor lays them out
  (``config.yaml``'s ``out``/``finetune_from`` and an evaluation's ``run_dir`` point into ``DIR``, not at
  the worker's temporary folder) and records them in ``state.json`` as they arrive.

Resume: a training's checkpoints stream back to the driver as they are written, so a study killed
mid-training resumes it from its last checkpoint on the next run, on whichever worker gets it: the
half-done run folder, from either executor, is shipped to the task, which continues it in place (one
killed before its first checkpoint starts again from step 0). Finished stages recorded in ``state.json``
are not rerun. A task lost to a dead worker or node is resubmitted in the same session from its last
streamed checkpoint (``max_attempts``); an exception in a stage fails the study as it would locally.
"""

from __future__ import annotations

import contextlib
import json
import queue
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from jedp.runs.folder import write_atomic
from jedp.study.executor import StageFn, critical_path, dependency_order
from jedp.study.progress import maybe_kill_worker
from jedp.study.runner import StageRunner
from jedp.study.stages import EVALUATE, Stage
from jedp.study.state import Study

RAY_MISSING = 'jedp reproduce --executor ray needs Ray: pip install -e ".[ray]"'
"""The error a missing ``ray`` package gives."""
LATE_FILES = ("checkpoints/latest.json", "summary.json")
"""Written last when a run folder is mirrored: they declare the rest complete (a checkpoint, a finished run)."""
INPUT_SKIP = ("checkpoints", "tb")
"""Top-level folders a downstream stage (evaluation, fine-tune) does not need from the run it reads."""
FLUSH_S = 1.0
"""Seconds between a task's progress messages (each also checks for a new checkpoint to send back)."""

Message = tuple[str, Any]
"""What a task yields: ``("steps", int)``, ``("run", RunFiles)``, ``("cost", dict)`` or
``("result", RunFiles | bytes)``."""


def import_ray() -> Any:
    """The ``ray`` module, imported only when the Ray executor is used; a clear error when it is missing."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(f"{RAY_MISSING} ({exc})") from exc
    return ray


# ---------------------------------------------------------------------------------------------- artifacts
@dataclass(frozen=True)
class RunFiles:
    """A run folder as data: its name and every file's bytes by relative POSIX path (hidden temp files out)."""

    name: str
    files: dict[str, bytes] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not _is_plain_name(self.name):
            raise ValueError(f"run folder name {self.name!r} is not a plain folder name")
        for rel in self.files:
            parts = PurePosixPath(rel).parts
            if PurePosixPath(rel).is_absolute() or not parts or not all(_is_plain_name(p) for p in parts):
                raise ValueError(f"run folder file {rel!r} is not a relative path inside the folder")

    @classmethod
    def pack(cls, run_dir: Path, skip: Sequence[str] = ()) -> RunFiles:
        """The files of ``run_dir``, leaving out top-level folders ``skip`` and hidden (temporary) files."""
        files = {}
        for path in sorted(run_dir.rglob("*")):
            rel = path.relative_to(run_dir)
            if path.is_file() and rel.parts[0] not in skip and not any(p.startswith(".") for p in rel.parts):
                files[rel.as_posix()] = path.read_bytes()
        return cls(run_dir.name, files)

    def unpack(self, parent: Path) -> Path:
        """Mirror the files into ``parent/NAME`` and return that folder.

        Changed files are replaced atomically, the pointer files (``LATE_FILES``) last and stale files
        (e.g. checkpoints the training has since dropped) after them, so a kill at any moment leaves a
        folder that resumes from a complete checkpoint.
        """
        root = parent / self.name
        root.mkdir(parents=True, exist_ok=True)
        for rel in sorted(self.files, key=lambda r: r in LATE_FILES):
            path = root / rel
            if not (path.is_file() and path.read_bytes() == self.files[rel]):
                path.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(path, self.files[rel])
        for path in sorted(root.rglob("*"), reverse=True):  # children before their folders
            rel = path.relative_to(root).as_posix()
            if path.is_file() and rel not in self.files:
                path.unlink()
            elif path.is_dir() and not any(path.iterdir()):
                path.rmdir()
        return root


def _is_plain_name(name: str) -> bool:
    return bool(name) and name not in (".", "..") and "/" not in name and "\\" not in name


def relocate_run(run_dir: Path, out: str | Path, finetune_from: str | None) -> None:
    """Point ``config.yaml``'s ``out`` (and ``finetune_from``) at where the folder (and its source) now are.

    A run folder's config records the paths it was trained with; after moving between the driver and a
    worker they must name this machine's copies, or a resumed fine-tune would look for its source model on
    another machine and the driver's folders would name a worker's deleted temporary folder.
    """
    import yaml

    path = run_dir / "config.yaml"
    raw = yaml.safe_load(path.read_text())
    train = raw["train"]
    new: dict[str, Any] = {"out": str(out)}
    if train.get("finetune_from") and finetune_from is not None:
        new["finetune_from"] = str(finetune_from)
    if any(train.get(k) != v for k, v in new.items()):
        train.update(new)
        write_atomic(path, yaml.safe_dump(raw, sort_keys=False))


# ---------------------------------------------------------------------------------------------- the worker
class _TaskProgress:
    """The worker's stand-in for the driver's ``Progress``: batches steps into messages and, at each flush,
    sends the run folder back when it holds a checkpoint the driver has not seen yet."""

    def __init__(self, study: Study, key: str, emit: Callable[[Message], None], argv: list[str]) -> None:
        self.study, self.key, self.emit, self.argv = study, key, emit, argv
        self._steps = 0
        self._total = 0  # this attempt's steps (the fault injection's clock)
        self._t = time.monotonic()
        self._sent: bytes | None = None

    def stage(self, name: str) -> None:
        pass  # the driver labels its own bar

    def advance_steps(self, n: int = 1) -> None:
        self._steps += n
        self._total += n
        maybe_kill_worker(self._total)
        if time.monotonic() - self._t >= FLUSH_S:
            self.flush()

    def flush(self, snapshot: bool = True) -> None:
        if snapshot:
            self._snapshot()
        if self._steps:
            self.emit(("steps", self._steps))
            self._steps = 0
        self._t = time.monotonic()

    def _snapshot(self) -> None:
        run = self.study.state["runs"].get(self.key)
        if run is None:  # an evaluation, or a training whose folder does not exist yet
            return
        pointer = Path(run) / "checkpoints" / "latest.json"
        mark = pointer.read_bytes() if pointer.exists() else b""
        if mark != self._sent:  # the first flush sends the new folder (so it is recorded), then each checkpoint
            self._sent = mark
            self.emit(("run", RunFiles.pack(Path(run))))


def _run_in_worker(
    stage: Stage, partial: RunFiles | None, argv: list[str], inputs: Sequence[RunFiles], emit: Callable[[Message], None]
) -> None:
    """Run ``stage`` with a ``StageRunner`` in a temporary folder; emit its progress and its artifacts."""
    with tempfile.TemporaryDirectory(prefix="jedp-stage-") as tmp:
        root = Path(tmp).resolve()
        with Study(root / "study", {}) as study:
            kwargs = dict(stage.params)
            for (name, dep), files in zip(stage.inputs.items(), inputs, strict=True):
                kwargs[name] = str(files.unpack(root / "inputs" / dep))
            if partial is not None:
                run = partial.unpack(study.out / "runs")
                relocate_run(run, study.out / "runs", kwargs.get("finetune_from"))
                study.state["runs"][stage.key] = str(run)
            progress = _TaskProgress(study, stage.key, emit, argv)
            output = StageRunner(study, progress)(stage, kwargs)
            progress.flush(snapshot=False)
            cost = study.state["cost"].get(stage.key)  # measured here, where the stage ran (none if reused)
            if cost is not None:
                emit(("cost", cost))
            if stage.kind == EVALUATE:
                emit(("result", Path(output["json_path"]).read_bytes()))
            else:
                emit(("result", RunFiles.pack(Path(output))))


def stage_task(stage: Stage, partial: RunFiles | None, argv: list[str], *inputs: RunFiles) -> Iterator[Message]:
    """The Ray task (a streaming generator): one stage, its inputs' files given in ``stage.inputs`` order.

    The stage reports through callbacks, and a generator can only yield from its own frame, so the stage
    runs in a thread and its messages come through a queue; the last one is ``("result", ...)``.
    """
    messages: queue.SimpleQueue[Message] = queue.SimpleQueue()

    def body() -> None:
        try:
            _run_in_worker(stage, partial, argv, inputs, messages.put)
        except BaseException as exc:
            messages.put(("error", exc))

    thread = threading.Thread(target=body, name=f"jedp-stage-{stage.key}", daemon=True)
    thread.start()
    while True:
        kind, payload = messages.get()
        if kind == "error":
            raise payload
        yield kind, payload
        if kind == "result":
            break
    thread.join()


# ---------------------------------------------------------------------------------------------- the driver
class RayExecutor:
    """Runs the study's stages as Ray tasks (see the module docstring); the driver keeps ``DIR`` and its state.

    A variant of the ``Executor`` protocol: ``run_stage`` must be the session's ``StageRunner``, whose study
    folder and progress bar the driver uses, while the stages themselves run in a ``StageRunner`` on a worker.
    ``address`` goes to ``ray.init`` (a running cluster, e.g. ``HEAD:6379``); without it a local Ray instance
    is started. If Ray is already initialised in this process, that instance is used and left running.
    """

    def __init__(
        self,
        address: str | None = None,
        *,
        init_kwargs: Mapping[str, Any] | None = None,
        max_attempts: int = 3,
        poll_s: float = 1.0,
    ) -> None:
        import_ray()  # fail before any work when Ray is missing
        if max_attempts < 1:
            raise ValueError(f"max_attempts must be >= 1, got {max_attempts}")
        self.address = address
        self.init_kwargs = dict(init_kwargs or {})
        self.max_attempts = max_attempts
        self.poll_s = poll_s

    def run(self, stages: Sequence[Stage], run_stage: StageFn) -> dict[str, Any]:
        if not isinstance(run_stage, StageRunner):
            raise TypeError("RayExecutor.run needs the session's StageRunner (it keeps the study folder and state)")
        order = dependency_order(stages)
        ray = import_ray()
        started = not ray.is_initialized()
        if started:
            local = {} if self.address else {"include_dashboard": False}
            ray.init(address=self.address, **{**local, **self.init_kwargs})
        try:
            return _Driver(ray, run_stage, order, self.max_attempts, self.poll_s).run()
        finally:
            if started:
                ray.shutdown()


@dataclass
class _Task:
    stage: Stage
    attempt: int
    steps: int = 0
    """Steps this attempt has reported (a resumed training reports its checkpoint's steps first)."""


class _Driver:
    """One session's scheduling loop: submit ready stages, take in their messages, write their artifacts."""

    def __init__(self, ray: Any, runner: StageRunner, order: list[Stage], max_attempts: int, poll_s: float) -> None:
        self.ray, self.runner, self.order = ray, runner, order
        self.max_attempts, self.poll_s = max_attempts, poll_s
        self.remote = ray.remote(stage_task)
        self.outputs: dict[str, Any] = {}
        self.counted: dict[str, int] = {}  # steps on the bar per stage key, across attempts
        self.inputs: dict[str, Any] = {}  # object refs of run folders that later stages read
        self.running: dict[Any, _Task] = {}
        self.node_cpus = self._largest_node_cpus()
        path = critical_path(order)
        self.priority = {s.key: (-path[s.key], i) for i, s in enumerate(order)}

    def _cluster_cpus(self) -> int:
        return max(1, int(self.ray.cluster_resources().get("CPU", 1)))

    def _largest_node_cpus(self) -> int:
        cpus = [n["Resources"].get("CPU", 0) for n in self.ray.nodes() if n.get("Alive")]
        return max(1, int(max(cpus, default=0) or self.ray.cluster_resources().get("CPU", 1)))

    def cpus(self, stage: Stage) -> int:
        """A training's envs each want a core; capped at the largest node, so every stage can be scheduled."""
        if stage.kind == EVALUATE:
            return 1
        return max(1, min(int(stage.params.get("n_envs", 1)), self.node_cpus))

    # ------------------------------------------------------------------------------------------ the loop
    def run(self) -> dict[str, Any]:
        for stage in self.order:
            done = self.runner.finished(stage)
            if done is not None:
                self.outputs[stage.key] = done
        pending = [s for s in self.order if s.key not in self.outputs]
        try:
            while pending or self.running:
                self.submit_ready(pending)
                self._label()
                if not self.running:  # cannot happen for a validated grid; never wait on nothing
                    raise RuntimeError(f"stages {[s.key for s in pending]} wait on stages that never ran")
                waiting, _ = self.ray.wait(list(self.running), num_returns=1, timeout=self.poll_s)
                for gen in waiting:
                    self.receive(gen)
            self._label()
        finally:
            for gen in self.running:  # an error or an interrupt: stop what is still running
                with contextlib.suppress(Exception):  # best effort: the task may have just finished
                    self.ray.cancel(gen, force=True)
        return {s.key: self.outputs[s.key] for s in self.order}

    def submit_ready(self, pending: list[Stage]) -> None:
        """Submit ready stages, longest remaining chain first, while the cluster has CPUs for them.

        Ray queues what it cannot place in no order of ours, so submitting every ready stage at once let a
        burst of 1-CPU evaluations hold the CPUs while trainings with hours of stages behind them waited. The
        driver asks for no more CPUs than the cluster has (re-read every round, so added nodes are used) and
        stops at the first ready stage that does not fit, so a training waiting for 2 CPUs is not starved
        by evaluations taking each CPU as it frees up.
        """
        ready = sorted(
            (s for s in pending if all(d in self.outputs for d in s.deps)), key=lambda s: self.priority[s.key]
        )
        if not ready:  # the usual round: nothing to place, so no need to ask the cluster
            return
        free = self._cluster_cpus() - sum(self.cpus(t.stage) for t in self.running.values())
        for stage in ready:
            need = self.cpus(stage)
            if need > free and self.running:
                break
            pending.remove(stage)
            self.submit(stage, attempt=1)
            free -= need

    def _label(self) -> None:
        done = sum(1 for s in self.order if s.key in self.outputs)
        self.runner.progress.stage(f"ray: {done}/{len(self.order)} stages done, {len(self.running)} submitted")

    def submit(self, stage: Stage, attempt: int) -> None:
        partial = None
        if stage.kind != EVALUATE and (run := self.runner.run_folder(stage.key)) is not None:
            partial = RunFiles.pack(run)  # half done (by either executor): the task continues it
        inputs = [self.input_ref(dep) for dep in stage.inputs.values()]
        # Retries are the driver's (from the last streamed checkpoint, not from the original arguments).
        options = {"num_cpus": self.cpus(stage), "num_returns": "streaming", "max_retries": 0, "name": stage.key}
        gen = self.remote.options(**options).remote(stage, partial, list(self.runner.progress.argv), *inputs)
        self.running[gen] = _Task(stage, attempt)

    def input_ref(self, key: str) -> Any:
        """The run folder of stage ``key`` in the object store, put once for every stage that reads it."""
        if key not in self.inputs:
            self.inputs[key] = self.ray.put(RunFiles.pack(Path(self.outputs[key]), skip=INPUT_SKIP))
        return self.inputs[key]

    def receive(self, gen: Any) -> None:
        task = self.running[gen]
        ray_exceptions = self.ray.exceptions
        try:
            kind, payload = self.ray.get(next(gen))
        except StopIteration:
            del self.running[gen]
            raise RuntimeError(f"stage {task.stage.key!r}: the Ray task ended without a result") from None
        except ray_exceptions.RayTaskError as exc:  # the stage itself failed: as it would locally
            del self.running[gen]
            cause = exc.cause if isinstance(exc.cause, Exception) else exc
            raise cause from exc
        except ray_exceptions.RayError as exc:  # the worker or its node died: try again from the last checkpoint
            del self.running[gen]
            if task.attempt >= self.max_attempts:
                raise RuntimeError(f"stage {task.stage.key!r} lost {task.attempt} times on Ray: {exc}") from exc
            print(f"stage {task.stage.key} lost ({type(exc).__name__}); resubmitting it", flush=True)
            self.submit(task.stage, task.attempt + 1)
            return
        if kind == "steps":
            task.steps += payload
            self._count(task.stage.key, task.steps)
        elif kind == "run":
            self.write_run(task.stage, payload)
        elif kind == "cost":
            self.runner.record_cost(task.stage.key, payload)
        elif kind == "result":
            del self.running[gen]
            self.finish(task.stage, payload)
        else:
            raise RuntimeError(f"stage {task.stage.key!r}: unknown message {kind!r} from its Ray task")

    def _count(self, key: str, steps: int) -> None:
        """Put the stage's new steps on the bar (a retried attempt first repeats the ones already counted)."""
        new = steps - self.counted.get(key, 0)
        if new > 0:
            self.counted[key] = steps
            self.runner.progress.advance_steps(new)

    # ------------------------------------------------------------------------------------------ artifacts
    def write_run(self, stage: Stage, files: RunFiles) -> Path:
        """Mirror a run folder under ``DIR/runs``, point its config at ``DIR``, and record it."""
        out = self.runner.study.out / "runs"
        run = files.unpack(out)
        source = stage.inputs.get("finetune_from")
        relocate_run(run, out, self.outputs.get(source) if source else None)
        if self.runner.study.state["runs"].get(stage.key) != str(run):
            self.runner.record_run(stage.key, run)
        else:  # already recorded: still save, so that a killed driver's state.json keeps this session's time
            self.runner.study.save()
        return run

    def finish(self, stage: Stage, payload: RunFiles | bytes) -> None:
        if stage.kind == EVALUATE:
            assert isinstance(payload, bytes)
            result = json.loads(payload)
            if "run_dir" in stage.inputs:  # a controller's evaluation has none
                result["run_dir"] = self.outputs[stage.inputs["run_dir"]]  # the driver's copy, as locally
            path = self.runner.eval_path(stage.key)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_atomic(path, json.dumps(result, indent=1, default=float))
            self.runner.record_eval(stage.key, path)
            self.outputs[stage.key] = {**result, "json_path": str(path)}
        else:
            assert isinstance(payload, RunFiles)
            self.outputs[stage.key] = str(self.write_run(stage, payload))
        self._count(stage.key, stage.steps)
