"""One GIF per method per anatomy: the seed-0 policies, each in the env it was trained or fine-tuned in."""

from __future__ import annotations

from pathlib import Path

from jedp.report.study_data import methods_in


def video_name(env_id: str, method: str) -> str:
    """``video_<anatomy>_<method>.gif``, the anatomy taken from the env id ("JEDP/Vessel-v1" -> vessel)."""
    return f"video_{env_id.split('/')[-1].split('-')[0].lower()}_{method}.gif"


def record_episode_gif(run: str | Path, env_id: str, path: Path, steps: int, size: tuple[int, int]) -> Path | str:
    """One episode of ``run``'s policy on target 0 of targetlist_B in ``env_id``, as a GIF at ``path``, seen by
    the env's framing camera (the whole anatomy and the target); a line saying why not where there is no GL."""
    import imageio.v2 as imageio

    from jedp.evaluate.evaluate import TrainedPolicy, make_eval_env

    env, _ = make_eval_env(run, env_id, target_list="B", render_mode="rgb_array", height=size[0], width=size[1])
    policy = TrainedPolicy(run)
    obs, _ = env.reset(seed=0, options={"target_index": 0})
    try:
        frames = [env.unwrapped.render_rgb()]
    except Exception as exc:
        env.close()
        return f"(videos skipped: no headless GL: {exc})"
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(policy(obs))
        frames.append(env.unwrapped.render_rgb())
        if term or trunc:
            break
    env.close()
    imageio.mimsave(path, frames, duration=0.06, loop=0)
    return path


def record_videos(out: Path, results: dict, info: dict, steps: int, size: tuple[int, int]) -> list[str]:
    """One episode per policy per environment, as GIFs (skipped cleanly where there is no GL).

    The env ids are the study's (``info["train_env"]``, ``info["transfer_env"]``).
    """
    seed0 = results["seeds"][0]
    made = []
    for m in methods_in(results):
        for env_id, run_key in ((info["train_env"], m), (info["transfer_env"], f"vessel_{m}")):
            gif = record_episode_gif(seed0["runs"][run_key], env_id, out / video_name(env_id, m), steps, size)
            if isinstance(gif, str):
                return [gif]
            made.append(gif.name)
    return made
