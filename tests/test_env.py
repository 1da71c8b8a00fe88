"""The gymnasium environment iao/NewEngland-v0 and its batched version."""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import drl
from drl.env import (
    EigenSource,
    EnvConfig,
    EnvConfigError,
    GainScaling,
    NewEnglandEnv,
    build_system,
)
from drl.reward import j_value
from drl.vec_env import NewEnglandVecEnv

EXACT = EnvConfig(eigen_source="exact")
SOURCES: list[EigenSource] = ["dmd", "exact"]


def _action(entries: dict[tuple[int, int], float]) -> np.ndarray:
    a = np.zeros((4, 19), dtype=np.float32)
    for (row, col), value in entries.items():
        a[row, col] = value
    return a.ravel()


#: Each actuated generator feeds back its own speed (stable, damping) / its own angle (unstable).
OWN_SPEED = _action({(i, 9 + g - 1): 0.5 for i, g in enumerate((4, 5, 6, 7))})
OWN_ANGLE = _action({(i, g - 1): 1.0 for i, g in enumerate((4, 5, 6, 7))})


@pytest.mark.parametrize("source", SOURCES)
def test_check_env_passes(source: EigenSource) -> None:
    env = gym.make(drl.ENV_ID, config=EnvConfig(eigen_source=source))
    with warnings.catch_warnings():
        # the observation is unbounded (an unstable loop grows until the episode ends)
        warnings.filterwarnings("ignore", message=".*Box observation space.*infinity")
        check_env(env.unwrapped)
    assert env.observation_space.shape == (19,)
    box = env.action_space
    assert isinstance(box, gym.spaces.Box) and box.shape == (76,)
    assert box.low.min() == -1.0 and box.high.max() == 1.0


def test_reset_seed_determinism() -> None:
    env = NewEnglandEnv(EXACT)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.1, 0.1, size=(5, 76)).astype(np.float32)
    runs = []
    for _ in range(2):
        obs, info = env.reset(seed=11)
        steps = [env.step(a) for a in actions]
        runs.append((obs, [s[0] for s in steps], [s[1] for s in steps]))
        assert info["episode_seed"] == 11
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(np.array(runs[0][1]), np.array(runs[1][1]))
    assert runs[0][2] == runs[1][2]
    other, _ = env.reset(seed=12)
    assert not np.allclose(other, runs[0][0])
    # the first observation is the ringdown state: relative angles at most 0.15 rad (scaled 1.5)
    assert 0.0 < np.abs(runs[0][0][:9]).max() <= 1.5 + 1e-6


def test_open_loop_reward_is_minus_one_and_j0_is_interarea_im_squared() -> None:
    system = build_system(EXACT)
    ia = system.reference
    assert ia.shape == (1,)
    assert ia[0].real == pytest.approx(-0.26703, abs=1e-4)
    assert ia[0].imag == pytest.approx(3.73906, abs=1e-4)
    # intended form at K = 0: |Re^2 - Re^2| = 0, so J_0 = Im^2
    assert system.j_open == pytest.approx(ia[0].imag ** 2, rel=1e-9)
    assert system.j_open == pytest.approx(13.9806, abs=1e-3)
    env = NewEnglandEnv(EXACT)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(np.zeros(76, dtype=np.float32))
    assert reward == pytest.approx(-1.0, abs=1e-12)
    assert not terminated and not truncated
    assert abs(info["max_real"]) < 1e-9  # the neutral speed mode stays at 0


@pytest.mark.parametrize("normalize", [True, False])
def test_reward_is_minus_j_of_exact_eigenvalues(normalize: bool) -> None:
    cfg = EnvConfig(eigen_source="exact", normalize_j=normalize)
    system = build_system(cfg)
    K = system.scaling.gain(OWN_SPEED)
    lam = np.linalg.eigvals(system.lin.A - system.b_act @ K @ system.lin.C)
    j = j_value(lam, system.reference)
    env = NewEnglandEnv(cfg)
    env.reset(seed=0)
    _, reward, terminated, _, info = env.step(OWN_SPEED)
    assert not terminated
    assert info["j"] == pytest.approx(j, rel=1e-9)
    assert reward == pytest.approx(-j / (system.j_open if normalize else 1.0), rel=1e-9)
    # own-speed feedback damps the inter-area mode: J moves away from J_0
    paired = lam[np.argmin(np.abs(lam - system.reference[0]))]
    assert paired.real < system.reference[0].real
    assert j != pytest.approx(system.j_open, rel=1e-3)


def test_destabilizing_gain_gets_the_penalty_exact() -> None:
    system = build_system(EXACT)
    K = system.scaling.gain(OWN_ANGLE)
    max_re = np.linalg.eigvals(system.lin.A - system.b_act @ K @ system.lin.C).real.max()
    assert max_re == pytest.approx(1.0075, abs=1e-3)
    env = NewEnglandEnv(EXACT)
    env.reset(seed=0)
    _, reward, terminated, truncated, info = env.step(OWN_ANGLE)
    assert (reward, terminated, truncated) == (-300.0, True, False)
    assert info["max_real"] == pytest.approx(max_re, rel=1e-9)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(OWN_ANGLE)


def test_dmd_detects_the_unstable_loop_and_not_the_open_loop() -> None:
    cfg = EnvConfig()
    env = NewEnglandEnv(cfg)
    env.reset(seed=0)
    k, terminated, truncated = -1, False, False
    while not (terminated or truncated):
        _, reward, terminated, truncated, _ = env.step(OWN_ANGLE)
        k += 1
    assert terminated and reward == -300.0
    # not before the window is full (step 98: 100 observations) and the patience is used up
    assert cfg.dmd_window - 2 + cfg.dmd_patience - 1 <= k < cfg.max_steps - 1
    env.reset(seed=0)
    rewards = []
    for _ in range(cfg.max_steps):
        _, reward, terminated, truncated, info = env.step(np.zeros(76, dtype=np.float32))
        rewards.append(reward)
        assert not terminated
    assert truncated
    # until the window is full the reward is the open-loop -1, then DMD's estimate
    assert rewards[: cfg.dmd_window - 2] == [-1.0] * (cfg.dmd_window - 2)
    assert np.isfinite(info["max_real"]) and info["max_real"] < cfg.dmd_unstable_re_per_s


def test_observation_and_action_scaling() -> None:
    scaling = GainScaling.from_config(EnvConfig(), n_mac=10)
    rng = np.random.default_rng(3)
    y = np.concatenate([rng.normal(0, 0.1, 9), rng.normal(0, 1e-3, 10)])
    obs = scaling.observation(y)
    np.testing.assert_allclose(obs[:9], y[:9] / 0.1)
    np.testing.assert_allclose(obs[9:], (y[9:] - y[9:].mean()) / 1e-3)
    a = rng.uniform(-1, 1, 76)
    K = scaling.gain(a)
    assert K.shape == (4, 19)
    # u = -K y = -k_max A obs; the mean speed is not fed back
    np.testing.assert_allclose(K @ y, 0.05 * a.reshape(4, 19) @ obs, rtol=1e-12)
    np.testing.assert_allclose(K[:, 9:].sum(axis=1), 0.0, atol=1e-9)
    np.testing.assert_allclose(K @ np.r_[np.zeros(9), np.ones(10)], 0.0, atol=1e-9)
    # full action on one angle: 0.05 pu per 0.1 rad = 0.5 pu/rad, clipped beyond 1
    one = np.zeros(76)
    one[0] = 3.0
    assert scaling.gain(one)[0, 0] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="action: expected last axis of length 76"):
        scaling.gain(np.zeros(75))
    with pytest.raises(ValueError, match="y: expected last axis of length 19"):
        scaling.observation(np.zeros(18))


@pytest.mark.parametrize("source", SOURCES)
def test_vec_env_equals_single_envs(source: EigenSource) -> None:
    cfg = EnvConfig(eigen_source=source, max_steps=130, dmd_window=40, dmd_patience=5)
    seeds = [5, 6, 7]
    vec = NewEnglandVecEnv(cfg, num_envs=3)
    singles = [NewEnglandEnv(cfg) for _ in seeds]
    obs = vec.reset(seeds)
    for i, (env, s) in enumerate(zip(singles, seeds, strict=True)):
        np.testing.assert_allclose(env.reset(seed=s)[0], obs[i], rtol=1e-6)
    rng = np.random.default_rng(0)
    scales = np.array([0.0, 0.3, 1.0])[:, None]  # the last one goes unstable early
    done = [False] * 3
    for _ in range(cfg.max_steps):
        a = (rng.uniform(-1, 1, (3, 76)) * scales).astype(np.float32)
        a[2] = OWN_ANGLE
        step = vec.step(a)
        for i, env in enumerate(singles):
            assert step.stepped[i] == (not done[i])
            if done[i]:
                assert step.reward[i] == 0.0
                continue
            ob, r, te, tr, _ = env.step(a[i])
            np.testing.assert_allclose(ob, step.obs[i], rtol=1e-6, atol=1e-6)
            assert r == pytest.approx(step.reward[i], rel=1e-9, abs=1e-12)
            assert (te, tr) == (step.terminated[i], step.truncated[i])
            done[i] = te or tr
    assert done == [True, True, True]
    assert not vec.running.any()
    assert step.truncated[0] or step.terminated[0]


def test_vec_env_errors() -> None:
    with pytest.raises(ValueError, match="num_envs"):
        NewEnglandVecEnv(EXACT, num_envs=0)
    vec = NewEnglandVecEnv(EXACT, num_envs=2)
    with pytest.raises(RuntimeError, match="reset"):
        vec.step(np.zeros((2, 76)))
    with pytest.raises(ValueError, match="seeds: expected 2"):
        vec.reset([1])
    vec.reset([1, 2])
    with pytest.raises(ValueError, match=r"actions: expected shape \(2, 76\)"):
        vec.step(np.zeros((2, 75)))


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"eigen_source": "svd"}, "eigen_source"),
        ({"modes": "all"}, "modes"),
        ({"k_max": 0.0}, "k_max"),
        ({"dmd_window": 2}, "dmd_window"),
        ({"dmd_rank": 60, "dmd_window": 50}, "dmd_rank: expected at most"),
        ({"actuated": (4, 4)}, "actuated"),
        ({"max_steps": 0}, "max_steps"),
        ({"noise_sigma": -1.0}, "noise_sigma"),
        ({"reward": "energy"}, "reward: expected 'j' or 'p_index'"),
        ({"p_scale": 0.0}, "p_scale"),
    ],
)
def test_config_errors_name_the_field(changes: dict[str, object], match: str) -> None:
    with pytest.raises(EnvConfigError, match=match):
        EnvConfig(**changes)  # type: ignore[arg-type]


def test_build_system_errors() -> None:
    with pytest.raises(EnvConfigError, match="dmd_rank: expected at least 17"):
        build_system(EnvConfig(modes="electromechanical", dmd_rank=4))
    with pytest.raises(EnvConfigError, match="normalize_j"):
        build_system(EnvConfig(beta=0.0))
    em = build_system(EnvConfig(eigen_source="exact", modes="electromechanical"))
    assert em.reference.size == 9
    assert em.j_open == pytest.approx(np.sum(em.reference.imag**2), rel=1e-9)


@pytest.fixture
def one_torch_thread() -> Iterator[None]:
    """Small networks on a shared 2-core machine: more threads only wait for each other."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.mark.usefixtures("one_torch_thread")
def test_stable_baselines3_ddpg_runs_unchanged() -> None:
    sb3 = pytest.importorskip("stable_baselines3")
    env = gym.make(drl.ENV_ID, config=EnvConfig(max_steps=100, dmd_window=50))
    model = sb3.DDPG("MlpPolicy", env, learning_starts=50, batch_size=32, buffer_size=1000,
                     gamma=0.95, seed=0, policy_kwargs={"net_arch": [64]},
                     device="cpu")  # fmt: skip
    model.learn(total_timesteps=200)
    assert model.num_timesteps == 200
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (76,) and np.all(np.abs(action) <= 1.0)


def test_p_index_reward_is_minus_p_of_the_next_measurement() -> None:
    from toolbox.metrics import p_index

    cfg = EnvConfig(eigen_source="exact", reward="p_index", noise_sigma=0.0)
    system = build_system(cfg)
    env = NewEnglandEnv(cfg)
    env.reset(seed=4)
    x = system.initial_state(4)
    action = np.zeros(76, dtype=np.float32)
    for _ in range(3):
        _, reward, terminated, _, _ = env.step(action)
        x = system.plant.a_d @ x
        want = -float(p_index(system.plant.c @ x, n_mac=10)) / cfg.p_scale
        assert reward == pytest.approx(want, rel=1e-9)
        assert not terminated
    # the penalty still ends an unstable episode
    bad = EnvConfig(eigen_source="exact", reward="p_index", k_max=1.0)
    env = NewEnglandEnv(bad)
    env.reset(seed=0)
    _, reward, terminated, _, _ = env.step(np.ones(76, dtype=np.float32))
    assert terminated and reward == -bad.unstable_penalty
