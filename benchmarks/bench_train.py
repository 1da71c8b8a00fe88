"""Environment steps per second *with learning*: this trainer against Stable-Baselines3's DDPG.

Usage: ``PYTHONPATH=. python benchmarks/bench_train.py [--rounds 3] [--sb3-steps 2000]
[--json out.json]``.

Both learn on ``iao/NewEngland-v0`` with the ``paper`` preset's environment (500 steps of 0.02 s,
noise 0.01, the DMD reward) and the same learner: actor and critic with one hidden layer of 64
ReLU units, minibatch 32, replay 1000, gamma 0.95, learning rates 1e-4, tau 0.005, Gaussian
exploration 0.1, ``torch.set_num_threads(1)`` for both (small networks gain nothing from more
threads, and on a shared 2-core machine they lose). What differs is the loop:

- ``ours``: :func:`drl.train.train` with the ``paper`` preset, cut to ``--rounds`` rounds of 25
  episodes stepped together by :class:`drl.vec_env.NewEnglandVecEnv`, one update per batched
  step (update-to-data ratio 1/25), prioritized replay; the timed call includes everything
  (episode resets, the DMD reward, updates, the learning-curve CSV and the checkpoints).
- ``sb3``: ``stable_baselines3.DDPG`` on one ``gym.make`` environment, one update per
  environment step (its default ``train_freq=1, gradient_steps=1``), uniform replay. A first
  ``learn`` covers its ``learning_starts``; the timed ``learn`` continues from there.

The ratio ours/sb3 is printed (the goal is >= 10), as is the wall time of the full ``paper``
preset (5000 x 500 = 2.5 M steps, an upper bound: unstable episodes end early) extrapolated from
our rate (the goal is < 10 minutes). Rows ``env only`` time the environments alone (zero
actions, no learning) to show what a step of the plant and its DMD reward costs, batched and not.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import drl
from drl.env import NewEnglandEnv, build_system
from drl.train import preset, train
from drl.vec_env import NewEnglandVecEnv
from toolbox.atomic import atomic_write_text

PAPER_STEPS = 5000 * 500
ROW = "{:<34}{:>12}{:>12}{:>10}"


def _threads() -> str:
    try:
        from threadpoolctl import threadpool_info  # type: ignore[import-untyped]

        return ", ".join(f"{i['internal_api']} {i['num_threads']}" for i in threadpool_info())
    except ImportError:
        return "threadpoolctl not installed"


def bench_ours(rounds: int) -> dict[str, float]:
    """Our trainer on the ``paper`` preset cut to ``rounds`` rounds."""
    cfg = preset("paper")
    cfg = replace(cfg, episodes=rounds * cfg.num_envs)
    build_system(cfg.env)
    torch.use_deterministic_algorithms(True)  # its first call imports torch._dynamo (~2 s)
    torch.use_deterministic_algorithms(False)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = train(cfg, out)
        wall = time.perf_counter() - start
    return {"steps": result.env_steps, "updates": result.updates, "wall_s": wall,
            "steps_per_s": result.env_steps / wall}  # fmt: skip


def bench_scheduler(rounds: int) -> dict[str, float]:
    """The ``scheduler`` preset cut to ``rounds`` rounds, and its whole run projected from the
    measured rate of decisions (every round has the same 25 x 20 decisions: none ends early)."""
    cfg = preset("scheduler")
    cfg = replace(cfg, episodes=rounds * cfg.num_envs, checkpoint_every=rounds * cfg.num_envs)
    build_system(cfg.env)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        result = train(cfg, out)
        wall = time.perf_counter() - start
    full = preset("scheduler")
    per_round = wall / rounds
    return {"decisions": result.env_steps, "wall_s": wall,
            "projected_s": per_round * full.episodes / full.num_envs}  # fmt: skip


def bench_sb3(steps: int) -> dict[str, float] | None:
    """Stable-Baselines3's DDPG with the same sizes on the same environment."""
    try:
        from stable_baselines3 import DDPG
        from stable_baselines3.common.noise import NormalActionNoise
    except ImportError:
        return None
    cfg = preset("paper")
    env = gym.make(drl.ENV_ID, config=cfg.env)
    act_dim = build_system(cfg.env).scaling.action_dim
    model = DDPG(
        "MlpPolicy", env, learning_rate=cfg.actor_lr, buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts, batch_size=cfg.batch_size, tau=cfg.tau,
        gamma=cfg.gamma, action_noise=NormalActionNoise(np.zeros(act_dim),
                                                        np.full(act_dim, cfg.exploration_sigma)),
        policy_kwargs={"net_arch": [cfg.hidden]}, seed=0, device="cpu",
    )  # fmt: skip
    model.learn(total_timesteps=cfg.learning_starts + 50)  # warm-up: past learning_starts
    start = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    wall = time.perf_counter() - start
    return {"steps": steps, "updates": steps, "wall_s": wall, "steps_per_s": steps / wall}


def bench_env_only(num_envs: int, steps: int) -> float:
    """Environment steps per second without learning (zero actions)."""
    cfg = preset("paper").env
    if num_envs == 1:
        env = NewEnglandEnv(cfg)
        env.reset(seed=0)
        zero = np.zeros(env.system.scaling.action_dim, dtype=np.float32)
        start = time.perf_counter()
        for k in range(steps):
            *_, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                env.reset(seed=k)
        return steps / (time.perf_counter() - start)
    vec = NewEnglandVecEnv(cfg, num_envs=num_envs)
    done = 0
    start = time.perf_counter()
    while done < steps:
        vec.reset(list(range(num_envs)))
        while vec.running.any():
            done += int(vec.step(np.zeros((num_envs, vec.action_dim))).stepped.sum())
    return done / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3, help="rounds of 25 episodes (ours)")
    parser.add_argument("--sb3-steps", type=int, default=2000, help="timed SB3 steps")
    parser.add_argument(
        "--scheduler-rounds",
        type=int,
        default=8,
        help="rounds of the scheduler preset to time (0: skip)",
    )
    parser.add_argument("--json", default=None, help="write the numbers here")
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"python {platform.python_version()}, torch {torch.__version__}, numpy "
          f"{np.__version__}, {os.cpu_count()} CPUs; BLAS threads: {_threads()}; "
          f"torch threads 1")  # fmt: skip
    env_rows = {f"env only, {n} env(s)": bench_env_only(n, 5000 if n == 1 else 20000)
                for n in (1, 25)}  # fmt: skip
    ours = bench_ours(args.rounds)
    sb3 = bench_sb3(args.sb3_steps)
    print(ROW.format("", "steps", "wall (s)", "steps/s"))
    for label, rate in env_rows.items():
        print(ROW.format(label, "", "", f"{rate:.0f}"))
    print(ROW.format("ours (25 envs, learning)", ours["steps"], f"{ours['wall_s']:.2f}",
                     f"{ours['steps_per_s']:.0f}"))  # fmt: skip
    report: dict[str, Any] = {"env_only_steps_per_s": env_rows, "ours": ours, "sb3": sb3}
    if sb3 is not None:
        print(ROW.format("sb3 DDPG (1 env, learning)", sb3["steps"], f"{sb3['wall_s']:.2f}",
                         f"{sb3['steps_per_s']:.0f}"))  # fmt: skip
        ratio = ours["steps_per_s"] / sb3["steps_per_s"]
        report["ratio"] = ratio
        print(f"ratio ours / sb3: {ratio:.1f} (goal >= 10)")
    else:
        print("stable-baselines3 not installed: pip install stable-baselines3")
    estimate = PAPER_STEPS / ours["steps_per_s"]
    report["paper_preset_estimate_s"] = estimate
    print(f"paper preset (2.5 M steps at our rate): {estimate:.0f} s = {estimate / 60:.1f} min "
          f"(goal < 10 min)")  # fmt: skip
    if args.scheduler_rounds:
        sched = bench_scheduler(args.scheduler_rounds)
        report["scheduler"] = sched
        print(f"scheduler preset: {sched['decisions']:.0f} decisions in {sched['wall_s']:.1f} s; "
              f"the 2000 episodes projected {sched['projected_s']:.0f} s = "
              f"{sched['projected_s'] / 60:.1f} min, {sched['projected_s'] / 600:.2f} of the "
              f"10 min goal")  # fmt: skip
    if args.json:
        atomic_write_text(args.json, json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
