"""Train PPO (Stable-Baselines3) on Handover-v0 for a stated wall time and write its learning curve.

    pip install -e ".[rl]"           # Stable-Baselines3
    python docs/examples/train_ppo.py --minutes 30 --out runs/ppo

Every rollout appends a row to OUT/curve.csv (rewritten atomically): the environment steps and wall time so
far, and, over the episodes that ended in that rollout, their number, mean return, success rate and mean
length. OUT/curve.png plots return and success against wall time; OUT/ppo.zip is the final agent. The run
stops at the first rollout end after ``--minutes``.

The settings are SB3's PPO defaults except a rollout of 256 steps per environment (an episode is at most
325), and one torch thread per process, which is what this 2-core machine runs fastest (docs/guides/rl.md,
"Threads"). ``--vec subproc`` runs each environment in its own process (SB3's SubprocVecEnv, forkserver).
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch

import sim  # noqa: F401 - registers the environments
from unimask.fileio import atomic_write

ENV_ID = "sim:unimask_sim/Handover-v0"
COLUMNS = ("env_steps", "wall_s", "episodes", "mean_return", "success_rate", "mean_length")


def make_env(predictor: str, seed: int):
    """A factory for one monitored Handover-v0 (flat observations), as SB3's vector envs want."""
    def build():
        from stable_baselines3.common.monitor import Monitor

        env = gym.make(ENV_ID, predictor=predictor, flatten=True)
        env = Monitor(env, info_keywords=("outcome",))
        env.reset(seed=seed)
        return env
    return build


def write_curve(rows: list[dict], out: Path) -> None:
    """OUT/curve.csv, atomically (a stop never leaves half a file)."""
    def write(tmp: Path) -> None:
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
    atomic_write(out / "curve.csv", write)


def plot_curve(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    done = [r for r in rows if r["episodes"]]
    minutes = [r["wall_s"] / 60 for r in done]
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
    top.plot(minutes, [r["mean_return"] for r in done], marker=".")
    top.set_ylabel("mean episode return")
    bottom.plot(minutes, [r["success_rate"] for r in done], marker=".")
    bottom.set_ylabel("success rate")
    bottom.set_xlabel("wall time [min]")
    top.set_title("PPO on Handover-v0 (episodes ended in each rollout)")
    fig.tight_layout()
    atomic_write(out / "curve.png", lambda tmp: fig.savefig(tmp, dpi=100, format="png"))


def expert_demonstrations(predictor: str, episodes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(observations, actions) of the testbed's own policy (``expert_action``) over ``episodes`` episodes."""
    env = gym.make(ENV_ID, predictor=predictor, flatten=True)
    observations, actions = [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + 10_000 + episode)  # seeds the agent's own episodes do not use
        done = False
        while not done:
            action = env.unwrapped.expert_action()
            observations.append(obs)
            actions.append(action)
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
    env.close()
    return np.array(observations, np.float32), np.array(actions, np.float32)


def clone_behaviour(model, observations: np.ndarray, actions: np.ndarray, epochs: int = 20) -> float:
    """Fit the PPO policy's mean action to the demonstrations (maximum likelihood, the action noise narrowed
    so that the first rollouts act like the expert); returns the last epoch's mean squared error."""
    policy = model.policy
    obs, act = torch.as_tensor(observations), torch.as_tensor(actions)
    optimiser = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(0)
    for _ in range(epochs):
        losses = []
        for batch in torch.randperm(len(obs), generator=generator).split(256):
            mean = policy.get_distribution(obs[batch]).distribution.mean
            loss = ((mean - act[batch]) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
            losses.append(loss.item())
    with torch.no_grad():
        policy.log_std.fill_(-1.5)  # sigma 0.22 of the action range: exploration that keeps a grasp
    return float(np.mean(losses))


def train(minutes: float, envs: int, vec: str, predictor: str, seed: int, out: Path,
          warm_start: int = 0) -> list[dict]:
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    class Curve(BaseCallback):
        """One row per rollout; stops the run after the wall time."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[dict] = []
            self.start = time.perf_counter()
            self.out_of_time = False
            self._ended: list[dict] = []

        def _on_step(self) -> bool:
            self._ended += [info["episode"] | {"outcome": info.get("outcome")}
                            for info in self.locals["infos"] if "episode" in info]
            # False stops learn(); set at a rollout's end, it is read in the next rollout, after the
            # finished one has been trained on.
            return not self.out_of_time

        def _on_rollout_end(self) -> None:
            ended, self._ended = self._ended, []
            returns = [e["r"] for e in ended]
            self.rows.append({"env_steps": self.num_timesteps, "wall_s": round(time.perf_counter() - self.start, 1),
                              "episodes": len(ended),
                              "mean_return": round(float(np.mean(returns)), 3) if ended else "",
                              "success_rate": round(float(np.mean([e["outcome"] == "success" for e in ended])), 3)
                              if ended else "",
                              "mean_length": round(float(np.mean([e["l"] for e in ended])), 1) if ended else ""})
            write_curve(self.rows, out)
            last = self.rows[-1]
            print(f"{last['wall_s'] / 60:5.1f} min  {last['env_steps']:7d} steps  {last['episodes']:3d} episodes  "
                  f"return {last['mean_return']}  success {last['success_rate']}", flush=True)
            self.out_of_time = time.perf_counter() - self.start > minutes * 60

    factories = [make_env(predictor, seed + i) for i in range(envs)]
    vec_env = (SubprocVecEnv(factories, start_method="forkserver") if vec == "subproc" else DummyVecEnv(factories))
    # A fine-tune of a cloned policy wants smaller steps than PPO's defaults from scratch.
    fine_tune = {"learning_rate": 1e-4, "clip_range": 0.1, "n_epochs": 5} if warm_start else {}
    model = PPO("MlpPolicy", vec_env, n_steps=256, seed=seed, verbose=0, device="cpu", **fine_tune)
    if warm_start:
        start = time.perf_counter()
        observations, actions = expert_demonstrations(predictor, warm_start, seed)
        error = clone_behaviour(model, observations, actions)
        print(f"behaviour cloned from {warm_start} expert episodes ({len(actions)} steps, mean squared error "
              f"{error:.4f}) in {time.perf_counter() - start:.0f} s", flush=True)
    curve = Curve()
    model.learn(total_timesteps=10**9, callback=curve)
    model.save(out / "ppo.zip")
    vec_env.close()
    return curve.rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="wall time to train for [min]")
    parser.add_argument("--envs", type=int, default=4, help="environments stepped together")
    parser.add_argument("--vec", choices=("dummy", "subproc"), default="dummy", help="SB3's vector env")
    parser.add_argument("--predictor", default="zero-velocity", help="the environments' predictor")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/ppo"))
    parser.add_argument("--warm-start", type=int, default=0, metavar="EPISODES",
                        help="clone the testbed's own policy over this many episodes first (0: PPO from scratch)")
    args = parser.parse_args(argv)
    if args.minutes <= 0 or args.envs < 1 or args.warm_start < 0:
        parser.error(f"--minutes must be > 0, --envs >= 1 and --warm-start >= 0, got {args.minutes}, {args.envs} "
                     f"and {args.warm_start}")
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        parser.error("needs Stable-Baselines3: pip install -e '.[rl]'")
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = train(args.minutes, args.envs, args.vec, args.predictor, args.seed, args.out, args.warm_start)
    plot_curve(rows, args.out)
    print(f"wrote {args.out / 'curve.csv'}, curve.png, ppo.zip")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
