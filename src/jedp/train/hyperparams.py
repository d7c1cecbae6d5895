"""Read PPO hyperparameters from an rl-zoo3-style YAML file."""

from __future__ import annotations

import ast
from importlib import resources
from pathlib import Path
from typing import Any

import torch.nn as nn
import yaml

DEFAULT_HYPERPARAMS = Path(str(resources.files("jedp") / "data" / "ppo.yml"))
_ACTIVATIONS = {"nn.Tanh": nn.Tanh, "nn.ReLU": nn.ReLU, "nn.ELU": nn.ELU}
#: Keys of the zoo format that are not PPO constructor arguments.
_ZOO_ONLY = ("n_envs", "n_timesteps", "policy", "normalize", "callback")


def _parse_policy_kwargs(text: str) -> dict[str, Any]:
    """Evaluate zoo's ``policy_kwargs`` string safely (dicts, lists, numbers and ``nn.<Activation>``)."""
    tree = ast.parse(text, mode="eval")

    def ev(node: ast.AST) -> Any:
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict":
            return {kw.arg: ev(kw.value) for kw in node.keywords}
        if isinstance(node, ast.Dict):
            return {ev(k): ev(v) for k, v in zip(node.keys, node.values, strict=True)}
        if isinstance(node, ast.List):
            return [ev(e) for e in node.elts]
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
            name = f"{node.value.id}.{node.attr}"
            if name in _ACTIVATIONS:
                return _ACTIVATIONS[name]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub):
            return -ev(node.operand)
        if isinstance(node, ast.Constant):
            return node.value
        raise ValueError(f"unsupported expression in policy_kwargs: {ast.dump(node)}")

    return ev(tree.body)


def _anatomy_entry_key(env_id: str) -> str:
    """The ppo.yml entry an anatomy names for its env (``AnatomyEntry.hyperparams``), else ``env_id``."""
    from jedp.anatomies import ANATOMIES

    return next((e.hyperparams_key for e in ANATOMIES.values() if e.env_id == env_id), env_id)


def load_hyperparams(env_id: str, path: str | Path | None = None) -> dict[str, Any]:
    """Return ``{"ppo": kwargs for PPO(...), "normalize": VecNormalize kwargs, "callbacks": [...], ...}``."""
    path = Path(path) if path else DEFAULT_HYPERPARAMS
    table = yaml.safe_load(Path(path).read_text())
    key = env_id if env_id in table else _anatomy_entry_key(env_id)
    if key not in table:
        raise ValueError(f"no hyperparameters for {env_id!r} in {path} (have {sorted(table)})")
    raw = dict(table[key])
    ppo = {k: v for k, v in raw.items() if k not in _ZOO_ONLY}
    if "policy_kwargs" in ppo:
        ppo["policy_kwargs"] = _parse_policy_kwargs(ppo["policy_kwargs"])
    for key in ("learning_rate", "clip_range", "target_kl", "gamma", "gae_lambda", "ent_coef", "vf_coef"):
        if key in ppo:
            ppo[key] = float(ppo[key])
    normalize = raw.get("normalize", False)
    if isinstance(normalize, str):
        normalize = ast.literal_eval(normalize)
    elif normalize is True:
        normalize = {}
    callbacks = []
    for entry in raw.get("callback", []) or []:
        ((name, kwargs),) = entry.items()
        callbacks.append((name, kwargs or {}))
    return {
        "ppo": ppo,
        "policy": raw.get("policy", "MlpPolicy"),
        "normalize": normalize or None,
        "callbacks": callbacks,
        "n_envs": int(raw.get("n_envs", 1)),
        "n_timesteps": int(float(raw.get("n_timesteps", 1e5))),
        "source": str(path),
    }
