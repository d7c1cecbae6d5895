"""Environment throughput: RL steps per second of one single-threaded process, and where the time goes.

For ``JEDP/Stomach-v0`` and ``JEDP/Vessel-v0`` two scenarios are timed:

* ``random``: uniform random actions over the whole action box through the registered env (``gym.make``
  wrappers included, as an RL learner sees it), resetting when an episode ends;
* ``contact``: a contact-heavy scripted scenario: first drive into the wall (one cable pulled to its
  maximum, then insertion, until the contact flag ``obs[14]`` is 1), then small random actions around that
  pose (a mean-reverting command plus noise) on the unwrapped env, so no time limit pulls it away. The
  fraction of steps in contact is measured and reported.

For each case the same action sequence is run twice: once plain (the throughput), once with the physics'
MuJoCo calls wrapped in a timer (same trajectory, the env is deterministic): each control period is one
``mj_step2`` (its first substep), one ``mujoco.rollout`` call running the others and one ``mj_forward``, which
gives MuJoCo's own cost per substep and its share of an RL step; the rest is Python overhead (planning the
period's controls, sensing, observation, reward, wrappers). A bare ``mj_step`` loop from the scenario's final
state is timed too. Finally a cProfile of the stomach random case, top 10 by cumulative time.

Run: ``PYTHONPATH=src python benchmarks/env_throughput.py --steps 3000`` on an idle machine.
"""

from __future__ import annotations

import os

# One core: keep any BLAS/OpenMP pool to one thread (MuJoCo's mj_step is single-threaded anyway).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import platform  # noqa: E402
import pstats  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass, field, replace  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import mujoco  # noqa: E402
import mujoco.rollout  # noqa: E402
import numpy as np  # noqa: E402

import jedp  # noqa: E402  (registers the envs)

RESULTS = Path(__file__).resolve().parent / "results" / "env_throughput.md"
ACTION_LIMIT = 0.4
#: Cable pulled to drive into the wall, per env: C1 (+y) bends the tip into the stomach's cardia wall,
#: C2 (+z) into the vessel trunk's upper wall.
CONTACT_CABLE = {
    "JEDP/Stomach-v0": 0,
    "JEDP/Vessel-v0": 1,
    "JEDP/Stomach-v1": 0,
    "JEDP/Vessel-v1": 1,
    "JEDP/Stomach-v2": 0,
    "JEDP/Vessel-v2": 1,
}


def make_bench_env(spec: str) -> gym.Env:
    """``gym.make`` of ``ENV_ID`` or of ``ENV_ID@field=value,...``: the env with those ``SimConfig`` fields changed
    (e.g. ``JEDP/Stomach-v2@solver_iterations=15``), so a time-stepping candidate is timed beside the registered
    settings in one interleaved run."""
    from jedp.anatomies.registry import anatomy_of_env

    env_id, _, fields = spec.partition("@")
    if not fields:
        return gym.make(env_id)
    changes = {}
    for item in fields.split(","):
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--envs {spec!r}: expected ENV_ID@field=value,... (SimConfig fields)")
        changes[key] = _field_value(value)
    return gym.make(env_id, sim=replace(anatomy_of_env(env_id).sim_config(), **changes))


def _field_value(text: str) -> bool | int | float | str:
    """``true`` / ``false``, an int, a float, else the string itself (``jacobian=dense``)."""
    if text.lower() in ("true", "false"):
        return text.lower() == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass
class Result:
    env_id: str
    scenario: str
    steps: int
    wall_s: float
    repeat: int = 0
    resets: int = 0
    reset_s: float = 0.0
    contact_steps: int = 0
    mj_calls: int = 0
    mj_s: float = 0.0
    bare_mj_us: float = 0.0
    replay_mj_us: float = 0.0
    substeps: int = 0
    dt: float = 0.0
    """Simulated seconds per RL step (the env's decision period)."""
    mean_ncon: float = 0.0
    instrumented_wall_s: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s

    @property
    def sim_s_per_s(self) -> float:
        """Simulated seconds per core-second (envs with different decision periods compare on this)."""
        return self.steps_per_s * self.dt

    @property
    def episodes_per_min(self) -> float:
        """Episodes ended (resets) per core-minute, resets included in the time (the ``random`` case)."""
        return 60.0 * self.resets / self.wall_s

    @property
    def contact_fraction(self) -> float:
        return self.contact_steps / self.steps

    @property
    def mj_us(self) -> float:
        return 1e6 * self.mj_s / max(self.mj_calls, 1)

    def bound_ratio(self, mj_us: float) -> float:
        """RL steps/s over the rate of ``substeps`` bare ``mj_step`` calls of ``mj_us`` each."""
        return self.steps_per_s * self.substeps * mj_us * 1e-6

    @property
    def mj_share(self) -> float:
        return self.mj_s / self.instrumented_wall_s if self.instrumented_wall_s else float("nan")


class MjStepTimer:
    """Temporarily time the physics' MuJoCo calls (it calls them through the modules).

    A control period is at most one ``mj_step2`` (its first substep, where the previous period's closing
    ``mj_forward`` ran at the same state: ``EndoscopePhysics._run``), one ``mujoco.rollout`` call that runs the
    other substeps (``nstep`` ``mj_step``s) and one closing ``mj_forward``: all count as MuJoCo time; ``calls``
    counts substeps. Contacts are sampled at the end of each rollout (weighted by its substeps).
    """

    def __init__(self) -> None:
        self.calls = 0
        self.seconds = 0.0
        self.ncon = 0
        self._orig_rollout = mujoco.rollout.Rollout.rollout
        self._orig_forward = mujoco.mj_forward
        self._orig_step2 = mujoco.mj_step2

    def __enter__(self) -> MjStepTimer:
        orig_rollout, orig_forward, orig_step2 = self._orig_rollout, self._orig_forward, self._orig_step2
        clock = time.perf_counter

        def timed_rollout(rollout, model, data, *args, nstep, **kwargs):
            t = clock()
            out = orig_rollout(rollout, model, data, *args, nstep=nstep, **kwargs)
            self.seconds += clock() - t
            self.calls += nstep
            self.ncon += data[0].ncon * nstep
            return out

        def timed_forward(m, d):
            t = clock()
            orig_forward(m, d)
            self.seconds += clock() - t

        def timed_step2(m, d):
            t = clock()
            orig_step2(m, d)
            self.seconds += clock() - t
            self.calls += 1
            self.ncon += d.ncon

        mujoco.rollout.Rollout.rollout = timed_rollout
        mujoco.mj_forward = timed_forward
        mujoco.mj_step2 = timed_step2
        return self

    def __exit__(self, *exc) -> None:
        mujoco.rollout.Rollout.rollout = self._orig_rollout
        mujoco.mj_forward = self._orig_forward
        mujoco.mj_step2 = self._orig_step2


def bare_mj_step_us(env: gym.Env, n: int = 2000) -> float:
    """Cost of ``mj_step`` alone in a tight loop from the env's current state (state restored after)."""
    u = env.unwrapped
    snap = u.save_state()
    m, d = u.model, u.data
    step = mujoco.mj_step
    t = time.perf_counter()
    for _ in range(n):
        step(m, d)
    dt = time.perf_counter() - t
    u.restore_state(snap)
    return 1e6 * dt / n


class PeriodRecorder:
    """Record every control period's inputs (start state, warm start, per-substep controls) as the physics
    runs it (``EndoscopePhysics._run``), so that ``replay_mj_step_us`` can time bare ``mj_step`` calls on
    exactly the states the env visited."""

    def __init__(self) -> None:
        from jedp.sim.physics import EndoscopePhysics

        self.periods: list[tuple] = []
        self._cls = EndoscopePhysics
        self._orig = EndoscopePhysics._run

    def __enter__(self) -> PeriodRecorder:
        orig, full = self._orig, mujoco.mjtState.mjSTATE_FULLPHYSICS

        def recording(phys, controls, n, states=None):
            m, d = phys.model, phys.data
            state0 = np.empty(mujoco.mj_stateSize(m, full))
            mujoco.mj_getState(m, d, state0, full)
            self.periods.append((m, state0, d.qacc_warmstart.copy(), np.array(controls[:n]), int(phys._control_spec)))
            return orig(phys, controls, n, states)

        self._cls._run = recording
        return self

    def __exit__(self, *exc) -> None:
        self._cls._run = self._orig


def replay_seconds(periods: list[tuple]) -> tuple[float, int]:
    """Time of bare ``mj_step`` calls on the recorded periods, and their number: each period from its own start
    state and warm start, with its own controls set before every substep (``mj_setState``, as the rollout does),
    in a scratch ``MjData``. The physics bound on the same work as the env's, unlike a tight loop from one state
    (which, holding still, can be cheaper per step than the states an episode visits)."""
    full = mujoco.mjtState.mjSTATE_FULLPHYSICS
    step, set_state = mujoco.mj_step, mujoco.mj_setState
    data: dict[int, mujoco.MjData] = {}
    total, n = 0.0, 0
    clock = time.perf_counter
    for model, state0, warm, controls, spec in periods:
        d = data.setdefault(id(model), mujoco.MjData(model))
        set_state(model, d, state0, full)
        if warm is not None:
            d.qacc_warmstart[:] = warm
        t = clock()
        for row in controls:
            set_state(model, d, row, spec)
            step(model, d)
        total += clock() - t
        n += len(controls)
    return total, n


def replay_mj_step_us(periods: list[tuple]) -> float:
    """Cost of one ``mj_step`` on the recorded periods (``replay_seconds``), in µs."""
    total, n = replay_seconds(periods)
    return 1e6 * total / max(n, 1)


# ---------------------------------------------------------------- scenarios
def run_random(env: gym.Env, actions: np.ndarray, seed: int) -> tuple[float, int, float, int]:
    """Step through ``actions``; return (wall_s, resets, reset_s, contact_steps)."""
    env.reset(seed=seed)
    resets, reset_s, contacts = 0, 0.0, 0
    clock = time.perf_counter
    t0 = clock()
    for a in actions:
        obs, _, terminated, truncated, _ = env.step(a)
        contacts += obs[14] > 0.5
        if terminated or truncated:
            t = clock()
            env.reset()
            reset_s += clock() - t
            resets += 1
    return clock() - t0, resets, reset_s, int(contacts)


def drive_into_wall(
    env: gym.Env, env_id: str, cable: int, seed: int, press_steps: int = 3, max_steps: int = 300
) -> np.ndarray:
    """Pull ``cable`` to its maximum, then insert, until the contact flag is set; return that actuation.

    The cable keeps pulling ``press_steps`` steps past the first contact (the insertion stops), to press the
    tip into the wall a little.
    """
    u = env.unwrapped
    env.reset(seed=seed)
    cable_max = u.physics.robot_cfg.cable_max_mm
    touched = None
    for i in range(max_steps):
        a = np.zeros(5, np.float32)
        a[cable] = ACTION_LIMIT
        if touched is None and u.physics.pulls_mm[cable] >= cable_max:
            a[4] = ACTION_LIMIT
        obs, *_ = u.step(a)
        if touched is None and obs[14] > 0.5:
            touched = i
        if touched is not None and i - touched >= press_steps:
            return u.physics.actuation_mm.copy()
    raise RuntimeError(f"{env_id}: no wall contact within {max_steps} steps")


def jiggle_action(env: gym.Env, pose_mm: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The action that pulls the command halfway back to ``pose_mm``, plus ``noise``, within the action limit:
    held near a wall-contact pose, the robot jiggles against the wall instead of random-walking away."""
    u = env.unwrapped
    a = 0.5 * (pose_mm - u.physics.actuation_mm) / u.action_gains_mm + noise
    return np.clip(a, -ACTION_LIMIT, ACTION_LIMIT).astype(np.float32)


def run_contact(env: gym.Env, pose_mm: np.ndarray, snapshot, n: int, seed: int) -> tuple[float, int]:
    """From the wall-contact ``snapshot``, ``n`` small random actions around the pose; (wall_s, contacts).

    Each action pulls the command halfway back to ``pose_mm`` and adds uniform noise of +-0.05, so the
    robot jiggles against the wall instead of random-walking away from it.
    """
    u = env.unwrapped
    u.restore_state(snapshot)
    noise = np.random.default_rng(seed).uniform(-0.05, 0.05, (n, 5))
    contacts = 0
    clock = time.perf_counter
    t0 = clock()
    for i in range(n):
        obs, *_ = u.step(jiggle_action(env, pose_mm, noise[i]))
        contacts += obs[14] > 0.5
    return clock() - t0, int(contacts)


def bench_env(env_id: str, steps: int, seed: int) -> list[Result]:
    results = []
    env = make_bench_env(env_id)
    u = env.unwrapped
    substeps = u.physics.sim_cfg.substeps
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-ACTION_LIMIT, ACTION_LIMIT, (steps, 5)).astype(np.float32)
    run_random(env, actions[: min(50, steps)], seed)  # warm-up (imports, caches)

    wall, resets, reset_s, contacts = run_random(env, actions, seed)
    res = Result(env_id, "random", steps, wall, resets=resets, reset_s=reset_s, contact_steps=contacts, dt=u.dt)
    with MjStepTimer() as timer:
        t = time.perf_counter()
        run_random(env, actions, seed)
        res.instrumented_wall_s = time.perf_counter() - t
    res.mj_calls, res.mj_s, res.substeps = timer.calls, timer.seconds, substeps
    res.mean_ncon = timer.ncon / max(timer.calls, 1)
    res.bare_mj_us = bare_mj_step_us(env)
    with PeriodRecorder() as recorder:
        run_random(env, actions, seed)
    res.replay_mj_us = replay_mj_step_us(recorder.periods)
    del recorder
    results.append(res)

    pose = drive_into_wall(env, env_id, CONTACT_CABLE[env_id.partition("@")[0]], seed)
    snapshot = u.save_state()
    run_contact(env, pose, snapshot, min(50, steps), seed)  # warm-up
    wall, contacts = run_contact(env, pose, snapshot, steps, seed)
    res = Result(env_id, "contact", steps, wall, contact_steps=contacts, dt=u.dt)
    res.notes.append(f"drove into the wall at actuation {np.round(pose, 2).tolist()} mm (C1..C4, M)")
    with MjStepTimer() as timer:
        t = time.perf_counter()
        run_contact(env, pose, snapshot, steps, seed)
        res.instrumented_wall_s = time.perf_counter() - t
    res.mj_calls, res.mj_s, res.substeps = timer.calls, timer.seconds, substeps
    res.mean_ncon = timer.ncon / max(timer.calls, 1)
    res.bare_mj_us = bare_mj_step_us(env)
    with PeriodRecorder() as recorder:
        run_contact(env, pose, snapshot, steps, seed)
    res.replay_mj_us = replay_mj_step_us(recorder.periods)
    del recorder
    results.append(res)
    env.close()
    return results


def profile_stomach_random(steps: int, seed: int, top: int = 10) -> str:
    env = gym.make("JEDP/Stomach-v0")
    actions = np.random.default_rng(seed).uniform(-ACTION_LIMIT, ACTION_LIMIT, (steps, 5)).astype(np.float32)
    run_random(env, actions[:20], seed)
    prof = cProfile.Profile()
    prof.enable()
    run_random(env, actions, seed)
    prof.disable()
    env.close()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).strip_dirs().sort_stats("cumulative").print_stats(top)
    # Keep the table itself, drop the preamble's blank lines.
    return "\n".join(line.rstrip() for line in buf.getvalue().strip().splitlines())


# ---------------------------------------------------------------- report
def machine_description() -> dict[str, str]:
    from jedp.runs.machine import machine_info

    info = machine_info()
    load = ", ".join(f"{x:.2f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
    return {
        "platform": platform.platform(),
        "cpu": info["cpu"],
        "cpu count": f"{info['cores']} (usable by this process: {info['usable_cores']})",
        "load average at start (1, 5, 15 min)": load,
        "python": sys.version.split()[0] + f" ({platform.python_implementation()})",
        "mujoco": mujoco.__version__,
        "gymnasium": gym.__version__,
        "numpy": np.__version__,
        "jedp": jedp.__version__,
    }


def relative_rates(results: list[Result]) -> list[str]:
    """Each env's RL steps/s over the first env's, per scenario, within each repeat (the cases of one repeat run
    minutes apart, the repeats interleave them, so the median ratio is what to compare across a drifting host)."""
    first = results[0].env_id
    base = {(r.repeat, r.scenario): r.sim_s_per_s for r in results if r.env_id == first}
    out = []
    for env_id in dict.fromkeys(r.env_id for r in results if r.env_id != first):
        for scenario in dict.fromkeys(r.scenario for r in results):
            ratios = [
                r.sim_s_per_s / base[(r.repeat, scenario)]
                for r in results
                if r.env_id == env_id and r.scenario == scenario and (r.repeat, scenario) in base
            ]
            if ratios:
                each = ", ".join(f"{x:.2f}" for x in ratios)
                out.append(
                    f"* {env_id} / {first}, {scenario}, simulated s per core-s: median "
                    f"**{statistics.median(ratios):.2f}** "
                    f"over {len(ratios)} repeat(s) ({each})."
                )
    return out


def render_markdown(machine: dict[str, str], results: list[Result], profile: str, args, elapsed: float) -> str:
    lines = [
        "# Environment throughput",
        "",
        f"One process, single-threaded, {args.steps} RL steps per case (seed {args.seed}). One RL step = "
        + ", ".join(
            f"{r.substeps} MuJoCo steps of {1e3 * r.dt / r.substeps:.2f} ms in {r.env_id}"
            for r in {r.env_id: r for r in results}.values()
        )
        + " (control period / time step). Envs with different decision periods compare on simulated seconds "
        "per core-second.",
        "",
        "| | |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in machine.items()],
        "",
        "| repeat | env | scenario | RL steps/s | simulated s / core-s | episodes / core-min | ms / RL step "
        "| contact fraction | mean contacts "
        "| MuJoCo µs / substep (in env) | mj_step µs (bare loop) | mj_step µs (replay) "
        "| env / bound (bare loop) | env / bound (replay) | MuJoCo share of RL step "
        "| Python overhead / RL step (ms) | resets |",
        "|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in results:
        ms = 1e3 * r.wall_s / r.steps
        overhead_ms = 1e3 * (r.instrumented_wall_s - r.mj_s) / r.steps
        lines.append(
            f"| {r.repeat + 1} | {r.env_id} | {r.scenario} | {r.steps_per_s:.0f} | {r.sim_s_per_s:.2f} "
            f"| {r.episodes_per_min:.1f} | {ms:.3f} | {r.contact_fraction:.2f} "
            f"| {r.mean_ncon:.1f} | {r.mj_us:.1f} | {r.bare_mj_us:.1f} | {r.replay_mj_us:.1f} "
            f"| **{r.bound_ratio(r.bare_mj_us):.2f}** | **{r.bound_ratio(r.replay_mj_us):.2f}** | {r.mj_share:.0%} "
            f"| {overhead_ms:.3f} | {r.resets} |"
        )
    lines += [
        "",
        "* RL steps/s: plain run (no instrumentation). `random` goes through the `gym.make` wrappers "
        "(TimeLimit, OrderEnforcing, PassiveEnvChecker) and includes the resets; `contact` steps the "
        "unwrapped env.",
        "* MuJoCo µs / substep (in env): the physics' MuJoCo calls (per control period: an `mj_step2` for its "
        "first substep where the previous closing `mj_forward` ran at that state, one `mujoco.rollout` call for "
        "the others, one closing `mj_forward`), timed in a second, identical run, per substep; the MuJoCo share is "
        "their total over that run's wall time, and the Python overhead is the rest of that run's time per RL step.",
        "* mj_step µs (bare loop): 2000 `mj_step` calls in a tight loop from the case's final state, controls held.",
        "* mj_step µs (replay): the same run's control periods replayed as bare `mj_step` calls, each period from "
        "its own start state and warm start with its own per-substep controls (`replay_mj_step_us`): the "
        "physics of exactly the states the env visited, no env code.",
        "* env / bound: RL steps/s over the rate of one RL step's substeps of bare `mj_step` (1 = no overhead).",
        "* contact fraction: steps whose observation has the contact flag (obs[14]) set.",
    ]
    for r in results:
        if r.repeat == 0:
            for note in r.notes:
                lines.append(f"* {r.env_id} {r.scenario}: {note}.")
    lines += relative_rates(results)
    lines += [
        "",
        f"## cProfile: JEDP/Stomach-v0 random, {args.profile_steps} steps, top 10 by cumulative time",
        "",
        "```",
        profile,
        "```",
        "",
        f"Total benchmark wall time: {elapsed:.1f} s.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="RL steps per timed case")
    parser.add_argument("--out", type=Path, default=RESULTS, help="markdown report")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--envs",
        nargs="+",
        default=["JEDP/Stomach-v0", "JEDP/Vessel-v0", "JEDP/Stomach-v1"],
        help="env ids, each optionally with SimConfig changes: JEDP/Stomach-v2@solver_iterations=15",
    )
    parser.add_argument("--profile-steps", type=int, default=None, help="steps for cProfile (default: --steps)")
    parser.add_argument("--cpu", type=int, default=None, help="pin the process to this CPU (Linux)")
    parser.add_argument("--repeats", type=int, default=1, help="interleaved repeats of every env's cases")
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error("--steps must be >= 1")
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    args.profile_steps = args.profile_steps or args.steps
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})

    t0 = time.perf_counter()
    machine = machine_description()
    for k, v in machine.items():
        print(f"{k:>38}: {v}")
    results: list[Result] = []
    for rep in range(args.repeats):
        for env_id in args.envs:
            for r in bench_env(env_id, args.steps, args.seed):
                r.repeat = rep
                results.append(r)
                print(
                    f"{r.env_id:>16} {r.scenario:>8}: {r.steps_per_s:7.0f} steps/s, contact "
                    f"{r.contact_fraction:.2f}, mj_step {r.mj_us:.1f} µs (bare {r.bare_mj_us:.1f}) x {r.substeps}, "
                    f"MuJoCo share {r.mj_share:.0%}",
                    flush=True,
                )
    profile = profile_stomach_random(args.profile_steps, args.seed)
    print(profile)
    elapsed = time.perf_counter() - t0
    if hasattr(os, "getloadavg"):
        # A load well above 1 means other processes shared the cores: the numbers are then pessimistic.
        machine["load average at end (1, 5, 15 min)"] = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(render_markdown(machine, results, profile, args, elapsed))
    print(f"\nwrote {args.out} ({elapsed:.1f} s)")


if __name__ == "__main__":
    main()
