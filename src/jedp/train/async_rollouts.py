"""Asynchronous rollouts: every env runs its own policy-and-step loop in a thread, with no lockstep.

SB3's ``collect_rollouts`` is lockstep: the policy acts on all envs at once, then the vector env steps them all
and waits for the slowest. On the contact-rich Stomach-v1 a step's cost varies with contact for many steps in
a row, so one env waits for the other, and the policy's forward pass runs while no env steps
(``benchmarks/rollout_overlap.py``: lockstep reaches 0.63 of the two-core physics bound, one policy-and-step loop
per thread 0.84).

:class:`AsyncRolloutPPO` is PPO whose rollout runs each env's ``n_steps`` in a thread of its own: normalize
its observation, run the policy on it (batch 1), step the env. The GIL is released in MuJoCo's rollout and in
torch's kernels, so the loops overlap. What changes against lockstep PPO (a semantic change, checked by
``benchmarks/rollout_learning_check.py``):

- **Observation statistics are frozen within a rollout** (as in Brax's PPO) and updated with the rollout's
  observations, in lockstep order, when it ends; lockstep VecNormalize updates them every vector step. The
  policy and the stored observations use the same frozen statistics.
- **Each env samples its actions from its own torch generator** (seeded from torch's global RNG, which the run's
  seed seeds), so what an env does never depends on which thread got there first.
- **The batch-1 policy step runs in numpy float32** (``_NumpyPolicyStep``, ~5x cheaper than torch's per-call
  dispatch): its actions, values and log-probs equal torch's up to float32 rounding. ``_EnvLoop.exact`` selects
  torch's kernels instead.

With ``vec_env="subproc"`` the loops run in **actor processes** instead of threads: each SB3 subprocess worker
steps its env with a copy of the policy (sent at every rollout with the frozen statistics and the env's
generator state), so neither the env's Python nor the policy's forward pass waits for the GIL. The loop is the
same code with the same inputs, so a run equals the threaded one bit for bit (a test checks it).

Everything else is PPO's: reward normalization, the time-limit bootstrap and the callbacks run after the
threads, step by step in lockstep order, exactly as ``VecNormalize`` and ``collect_rollouts`` would, so episode
logs, checkpoints and progress are unchanged. The same seed gives the same run, and a checkpoint (taken between
rollouts) holds the generators' states, so a resumed run equals an uninterrupted one. With observation
normalization off, the actions drawn from torch's global RNG and the exact policy step, one env's asynchronous
training equals lockstep PPO's bit for bit (a test checks it): only the changes above differ.
"""

from __future__ import annotations

import copy
import math
import pickle
import threading
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import DiagGaussianDistribution, sum_independent_dims
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecNormalize
from torch import nn

from jedp.train.normalize_replay import NormalizeReplay
from jedp.train.thread_vec_env import step_and_reset

__all__ = ["AsyncRolloutPPO", "use_async_rollouts"]


@dataclass
class _Trace:
    """One env's side of a rollout, filled by its thread."""

    obs: np.ndarray  # (n_steps, *obs_shape) normalized observations the policy acted on
    actions: np.ndarray
    values: np.ndarray
    log_probs: np.ndarray
    rewards: np.ndarray  # raw
    dones: np.ndarray
    new_obs: np.ndarray  # raw observation after each step (after the reset, on an episode's end)
    terminal_values: np.ndarray  # V(terminal observation) of time-limit truncations, else 0
    infos: list[dict] = field(default_factory=list)


class AsyncRolloutPPO(PPO):
    """PPO with :mod:`asynchronous rollouts <jedp.train.async_rollouts>` (one policy-and-step loop per env).

    It adds no saved state to PPO: its ``model.zip`` is an ordinary PPO file, and :func:`use_async_rollouts`
    turns a created or loaded PPO into one. The per-env generators' states travel in the exact-resume state.
    """

    _rollout_generators: list[th.Generator] | None = None
    _rollout_pool: ThreadPoolExecutor | None = None

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_rollout_generators", "_rollout_pool"]

    # ------------------------------------------------------------ generators (exact resume)
    def rollout_generator_states(self) -> list[th.Tensor]:
        return [g.get_state() for g in self._generators()]

    def set_rollout_generator_states(self, states: list[th.Tensor]) -> None:
        gens = self._generators()
        if len(states) != len(gens):
            raise ValueError(f"resume state holds {len(states)} rollout generators, the run has {len(gens)} envs")
        for g, s in zip(gens, states, strict=True):
            g.set_state(s)

    def _generators(self) -> list[th.Generator]:
        if self._rollout_generators is None:
            # Drawn from torch's global RNG, which SB3 seeds from the run's seed (and a fine-tune re-seeds):
            # the same seed gives the same generators, and lockstep PPO would have drawn its actions from it.
            seeds = th.randint(0, 2**62, (self.n_envs,)).tolist()
            self._rollout_generators = [th.Generator().manual_seed(int(s)) for s in seeds]
        return self._rollout_generators

    # ------------------------------------------------------------ the rollout
    def collect_rollouts(
        self, env: VecEnv, callback: BaseCallback, rollout_buffer: RolloutBuffer, n_rollout_steps: int
    ) -> bool:
        assert self._last_obs is not None, "No previous observation was provided"
        if self.use_sde:
            raise ValueError("asynchronous rollouts do not support gSDE (use_sde)")
        norm = self.get_vec_normalize_env()
        inner = norm.venv if norm is not None else env
        if not isinstance(inner, DummyVecEnv | SubprocVecEnv):  # ThreadVecEnv is a DummyVecEnv
            raise ValueError(f"asynchronous rollouts need thread, dummy or subproc envs, got {inner}")
        self.policy.set_training_mode(False)
        rollout_buffer.reset()
        callback.on_rollout_start()

        raw = self._last_original_obs if norm is not None else self._last_obs
        normalize = FrozenObsNormalizer.of(norm)
        if isinstance(inner, SubprocVecEnv):
            traces = self._actor_process_loops(inner, raw, normalize, n_rollout_steps)
        else:
            traces = self._thread_loops(inner, raw, normalize, n_rollout_steps)
        return self._replay(env, norm, traces, callback, rollout_buffer, n_rollout_steps)

    def _thread_loops(self, inner: DummyVecEnv, raw: np.ndarray, normalize, n: int) -> list[_Trace]:
        """Every env's loop in a thread of this process, on the shared policy."""
        gens = self._generators()
        if self._rollout_pool is None:
            self._rollout_pool = ThreadPoolExecutor(max_workers=inner.num_envs, thread_name_prefix="jedp-rollout")
        abort = threading.Event()
        loop = _EnvLoop(self.policy, self.observation_space, self.action_space)
        futures = [
            self._rollout_pool.submit(loop.run, inner.envs[i], raw[i], gens[i], normalize, n, abort)
            for i in range(inner.num_envs)
        ]
        try:
            done, _ = wait(futures, return_when=FIRST_EXCEPTION)
            for f in done:
                if f.exception() is not None:
                    raise f.exception()
        except BaseException:
            # A failed loop or a second Ctrl-C: stop the other loops at their next step instead of finishing
            # the rollout that is thrown away.
            abort.set()
            wait(futures)
            raise
        return [f.result() for f in futures]

    def _actor_process_loops(self, inner: SubprocVecEnv, raw: np.ndarray, normalize, n: int) -> list[_Trace]:
        """Every env's loop in its SB3 worker process, on a copy of the policy; the generators come back advanced."""
        gens = self._generators()
        loop = _EnvLoop(self.policy, self.observation_space, self.action_space)
        # One message per worker before any answer is read, so the workers run at the same time. The outer
        # training wrapper's ``apply`` (jedp.train.resume_state.SnapshotEnv) runs the loop next to the env.
        # Plain pickle (the pipe's pickler would move tensors through shared memory), the policy once for all.
        loop_blob = pickle.dumps(loop)
        for i, remote in enumerate(inner.remotes):
            payload = pickle.dumps((raw[i], gens[i].get_state(), normalize, n))
            remote.send(("env_method", ("apply", (_run_in_worker, loop_blob, payload), {})))
        answers = [remote.recv() for remote in inner.remotes]
        for answer in answers:
            if isinstance(answer, BaseException):
                raise answer
        for gen, (_, state) in zip(gens, answers, strict=True):
            gen.set_state(th.from_numpy(state))
        return [trace for trace, _ in answers]

    def _replay(self, env, norm, traces: list[_Trace], callback, buffer: RolloutBuffer, n: int) -> bool:
        """What lockstep VecNormalize and ``collect_rollouts`` do after each vector step, in step order. The
        arithmetic that no callback can change (the normalizer's statistics, the normalized observations and
        rewards, the buffer's contents) runs on whole arrays first, with the same numbers bit for bit
        (:mod:`jedp.train.normalize_replay`); the callbacks still see every step, with the VecNormalize in its
        state of that step."""
        raw_obs = np.stack([tr.new_obs for tr in traces], axis=1)  # (n, n_envs, *obs_shape)
        raw_rewards = np.stack([tr.rewards for tr in traces], axis=1)
        dones = np.stack([tr.dones for tr in traces], axis=1)
        replay = NormalizeReplay(norm, raw_obs, raw_rewards, dones) if norm is not None else None
        new_obs, rewards = (raw_obs, raw_rewards) if replay is None else (replay.obs, replay.rewards)
        for t in range(n):
            infos = [tr.infos[t] for tr in traces]
            if replay is not None:
                replay.apply(t, infos)
            self.num_timesteps += env.num_envs
            callback.update_locals({"new_obs": new_obs[t], "rewards": rewards[t], "dones": dones[t], "infos": infos})
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones[t])
        self._fill(buffer, traces, rewards, dones)
        self._last_obs = new_obs[-1]
        if norm is not None:
            self._last_original_obs = raw_obs[-1]
        with th.no_grad():
            values = self.policy.predict_values(th.as_tensor(self._last_obs))
        buffer.compute_returns_and_advantage(last_values=values, dones=dones[-1])
        callback.update_locals({"new_obs": self._last_obs, "dones": dones[-1]})
        callback.on_rollout_end()
        return True

    def _fill(self, buffer: RolloutBuffer, traces: list[_Trace], rewards: np.ndarray, dones: np.ndarray) -> None:
        """``RolloutBuffer.add`` for every step at once (the same values in the same arrays): the time-limit
        bootstrap added to the rewards, each step's episode starts the previous step's dones."""
        n, n_envs = dones.shape
        bootstrap = np.stack([tr.terminal_values for tr in traces], axis=1)
        buffer.observations[:n] = np.stack([tr.obs for tr in traces], axis=1).reshape(buffer.observations[:n].shape)
        buffer.actions[:n] = np.stack([tr.actions for tr in traces], axis=1).reshape((n, n_envs, buffer.action_dim))
        buffer.rewards[:n] = rewards + self.gamma * bootstrap
        buffer.episode_starts[0] = self._last_episode_starts
        buffer.episode_starts[1:n] = dones[:-1]
        buffer.values[:n] = np.stack([tr.values for tr in traces], axis=1)
        buffer.log_probs[:n] = np.stack([tr.log_probs for tr in traces], axis=1)
        buffer.pos = n
        buffer.full = n == buffer.buffer_size
        self._last_episode_starts = dones[-1]


class _EnvLoop:
    """One env's policy-and-step loop: in a thread on the training policy, or in a worker on a pickled copy."""

    exact: bool = False
    """True: the batch-1 policy step runs torch's kernels, so its numbers are lockstep PPO's bit for bit; False
    (the default): it runs in numpy, equal to them up to float32 rounding (a test checks it) and ~5x cheaper."""

    def __init__(self, policy, observation_space: spaces.Space, action_space: spaces.Space) -> None:
        if not isinstance(policy.action_dist, DiagGaussianDistribution):
            kind = type(policy.action_dist).__name__
            raise ValueError(f"asynchronous rollouts support Gaussian policies, got {kind}")
        self.policy, self.observation_space, self.action_space = policy, observation_space, action_space
        self._layers = _mlp_layers(policy)  # None: not a plain MLP, so _act goes through the modules
        # The batch-1 step in numpy (a float32 copy of this rollout's weights): a fifth of torch's per-call cost.
        self._numpy = None if self._layers is None or self.exact else _NumpyPolicyStep(self._layers, policy.log_std)
        # The training process's intra-op thread count (one: jedp.train.runner), also in an actor process.
        self.torch_threads = th.get_num_threads()

    def run(self, env, obs_raw: np.ndarray, gen: th.Generator, normalize, n: int, abort=None) -> _Trace:
        """``n`` policy-and-step iterations on ``env``; ``abort`` (an Event) stops it at the next step."""
        space = self.action_space
        tr = _Trace(
            obs=np.empty((n, *self.observation_space.shape), np.float32),
            actions=np.empty((n, *space.shape), np.float32),
            values=np.empty(n, np.float32),
            log_probs=np.empty(n, np.float32),
            rewards=np.empty(n, np.float32),
            dones=np.empty(n, bool),
            new_obs=np.empty((n, *self.observation_space.shape), np.float32),
            terminal_values=np.zeros(n, np.float32),
        )
        clip = isinstance(space, spaces.Box) and not self.policy.squash_output
        th.set_num_threads(self.torch_threads)
        with th.no_grad():
            for t in range(n):
                if abort is not None and abort.is_set():
                    raise RuntimeError("rollout aborted")
                obs = normalize(obs_raw)
                action, value, log_prob = self._act(obs, gen)
                tr.obs[t], tr.actions[t], tr.values[t], tr.log_probs[t] = obs, action, value, log_prob
                step_action = np.clip(action, space.low, space.high) if clip else action
                obs_raw, reward, done, info, _ = step_and_reset(env, step_action)
                if done and info["TimeLimit.truncated"]:
                    terminal = th.as_tensor(normalize(info["terminal_observation"])[None])
                    tr.terminal_values[t] = float(self.policy.predict_values(terminal)[0, 0])
                tr.rewards[t], tr.dones[t], tr.new_obs[t] = reward, done, obs_raw
                tr.infos.append(info)
        return tr

    def _act(self, obs: np.ndarray, gen: th.Generator) -> tuple[np.ndarray, float, float]:
        """The policy's sample for one observation, with the env's own generator (``ActorCriticPolicy.forward``)."""
        if self._numpy is not None:
            return self._numpy(obs, th.randn((1, self._numpy.action_dim), generator=gen).numpy()[0])
        if self._layers:
            return self._act_functional(obs, gen)
        policy = self.policy
        obs_t = th.as_tensor(obs[None])
        features = policy.extract_features(obs_t)
        if policy.share_features_extractor:
            latent_pi, latent_vf = policy.mlp_extractor(features)
        else:
            latent_pi = policy.mlp_extractor.forward_actor(features[0])
            latent_vf = policy.mlp_extractor.forward_critic(features[1])
        # DiagGaussianDistribution.proba_distribution, but local: the policy's ``action_dist`` object is shared by
        # the threads, and each call would overwrite the others' distribution.
        mean = policy.action_net(latent_pi)
        normal = th.distributions.Normal(mean, th.ones_like(mean) * policy.log_std.exp(), validate_args=False)
        action = mean + normal.stddev * th.randn(mean.shape, generator=gen)
        log_prob = sum_independent_dims(normal.log_prob(action))
        value = policy.value_net(latent_vf)
        return action[0].numpy(), float(value[0, 0]), float(log_prob[0])

    def _act_functional(self, obs: np.ndarray, gen: th.Generator) -> tuple[np.ndarray, float, float]:
        """``_act`` on the layers' tensors directly: the same kernels in the same order, so the same numbers bit
        for bit (a test checks it), without the modules' and the distribution's per-call Python (half the time
        of a batch-1 step on the paper's MLP)."""
        pi_layers, vf_layers, (aw, ab), (vw, vb) = self._layers
        x = th.as_tensor(obs[None])
        latent_pi = x
        for w, b, act in pi_layers:
            latent_pi = act(F.linear(latent_pi, w, b))
        latent_vf = x
        for w, b, act in vf_layers:
            latent_vf = act(F.linear(latent_vf, w, b))
        mean = F.linear(latent_pi, aw, ab)
        std = th.ones_like(mean) * self.policy.log_std.exp()
        action = mean + std * th.randn(mean.shape, generator=gen)
        # Normal.log_prob, operation for operation, summed over the action dimensions.
        log_prob = (-((action - mean) ** 2) / (2 * std**2) - std.log() - _LOG_SQRT_2PI).sum(dim=1)
        value = F.linear(latent_vf, vw, vb)
        return action[0].numpy(), float(value[0, 0]), float(log_prob[0])

    def __getstate__(self) -> dict[str, Any]:
        # The copy a worker gets needs the networks: not the optimizer's moments, nor the last training batch's
        # distribution (tensors of the autograd graph).
        policy = copy.copy(self.policy)
        policy.__dict__ = {k: v for k, v in policy.__dict__.items() if k != "optimizer"}
        policy.action_dist = copy.copy(policy.action_dist)
        policy.action_dist.distribution = None
        # ``_layers`` holds the same parameter tensors, which pickle keeps shared with the copy's modules.
        return {**self.__dict__, "policy": policy}


_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
_ACTIVATIONS = {nn.Tanh: th.tanh, nn.ReLU: th.relu}
_NUMPY_ACTIVATIONS = {th.tanh: np.tanh, th.relu: lambda x: np.maximum(x, np.float32(0))}


class _NumpyPolicyStep:
    """``_EnvLoop._act_functional`` in numpy float32, on a copy of the layers' weights taken when the rollout starts
    (the weights change only between rollouts). At batch 1 a numpy call costs ~1 us against torch's ~5-10 us
    dispatch, and the step is ~20 calls; the numbers differ from torch's only by float32 rounding (the kernels sum
    in another order), which PPO's ratio exp(log_prob_new - log_prob_old) absorbs."""

    def __init__(self, layers: tuple, log_std: th.Tensor) -> None:
        def copy_of(w: th.Tensor, b: th.Tensor, act=None) -> tuple:
            # Weights transposed once, so that each layer is x @ W + b on a contiguous matrix.
            return w.detach().numpy().T.copy(), b.detach().numpy().copy(), _NUMPY_ACTIVATIONS.get(act)

        pi_layers, vf_layers, action_head, value_head = layers
        self.pi = [copy_of(*layer) for layer in pi_layers]
        self.vf = [copy_of(*layer) for layer in vf_layers]
        self.action_head, self.value_head = copy_of(*action_head), copy_of(*value_head)
        self.std = np.exp(log_std.detach().numpy()).astype(np.float32)
        self.log_std = np.log(self.std)
        self.action_dim = len(self.std)

    @staticmethod
    def _mlp(x: np.ndarray, layers: list, head: tuple) -> np.ndarray:
        for w, b, act in layers:
            x = act(x @ w + b)
        return x @ head[0] + head[1]

    def __call__(self, obs: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, float, float]:
        x = np.asarray(obs, np.float32)
        mean = self._mlp(x, self.pi, self.action_head)
        action = mean + self.std * noise
        log_prob = (-((action - mean) ** 2) / (2 * self.std**2) - self.log_std - np.float32(_LOG_SQRT_2PI)).sum()
        value = self._mlp(x, self.vf, self.value_head)
        return action, float(value[0]), float(log_prob)


def _mlp_layers(policy) -> tuple | None:
    """The (weight, bias, activation) of an MLP policy's actor and critic layers and its two heads, or None where
    the policy is not SB3's plain MLP on a flat observation (then ``_act`` goes through the modules)."""
    if type(policy.features_extractor).__name__ != "FlattenExtractor" or getattr(policy, "features_dim", 0) < 1:
        return None

    def chain(seq) -> list | None:
        mods = list(seq)
        if len(mods) % 2 or not all(isinstance(m, nn.Linear) for m in mods[::2]):
            return None
        acts = [_ACTIVATIONS.get(type(m)) for m in mods[1::2]]
        if None in acts:
            return None
        return [(lin.weight, lin.bias, act) for lin, act in zip(mods[::2], acts, strict=True)]

    pi, vf = chain(policy.mlp_extractor.policy_net), chain(policy.mlp_extractor.value_net)
    heads = (policy.action_net, policy.value_net)
    if pi is None or vf is None or not all(isinstance(h, nn.Linear) and h.bias is not None for h in heads):
        return None
    if any(b is None for _, b, _ in pi + vf):
        return None
    return pi, vf, (heads[0].weight, heads[0].bias), (heads[1].weight, heads[1].bias)


def _run_in_worker(env, loop_blob: bytes, payload: bytes) -> tuple[_Trace, np.ndarray] | BaseException:
    """An actor process's rollout (called through the worker's env): the trace and the generator's new state, or
    the exception, sent back as a value so that the worker lives on."""
    try:
        loop: _EnvLoop = pickle.loads(loop_blob)
        obs_raw, gen_state, normalize, n = pickle.loads(payload)
        gen = th.Generator()
        gen.set_state(gen_state)
        trace = loop.run(env, obs_raw, gen, normalize, n)
        return trace, gen.get_state().numpy()  # numpy: the pipe's pickler would share a tensor's memory
    except Exception as exc:  # re-raised by the training process
        return exc


@dataclass(frozen=True)
class FrozenObsNormalizer:
    """``VecNormalize.normalize_obs`` with the statistics as they were when the rollout started (they change only
    between rollouts), without its per-call deepcopy; picklable, so an actor process gets the same one."""

    mean: np.ndarray | None = None
    var: np.ndarray | None = None
    epsilon: float = 1e-8
    clip_obs: float = 10.0

    @classmethod
    def of(cls, norm: VecNormalize | None) -> FrozenObsNormalizer:
        if norm is None or not norm.norm_obs:
            return cls()
        return cls(norm.obs_rms.mean.copy(), norm.obs_rms.var.copy(), norm.epsilon, norm.clip_obs)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.mean is None:
            return np.asarray(obs, np.float32)
        # VecNormalize._normalize_obs, operation for operation.
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs).astype(
            np.float32
        )


def use_async_rollouts(model: Any) -> AsyncRolloutPPO:
    """Turn a (created or loaded) PPO into an :class:`AsyncRolloutPPO` (it adds methods, no saved state)."""
    if type(model) is not PPO:
        raise ValueError(f"asynchronous rollouts are built for PPO, not {type(model).__name__}")
    model.__class__ = AsyncRolloutPPO
    return model
