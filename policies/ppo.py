"""Recovery learned with stable-baselines3's PPO (`fino-twin train-policy --algo ppo`, the `[rl]` extra).

PPO trains in `fino_twin/BaxterRecovery-v0`'s state observation (the monitor's verdict, the action, its phase
and progress, the retries) over `SubprocVecEnv` workers, each seeded. A warm start by behaviour cloning
from the rule policy gives PPO the rule's behaviour to improve on instead of a uniform one. A checkpoint is
SB3's zip with one more member, `fino_twin.json`: the monitor's SHA-256, the spaces, the env config and the
steps done; it is refused against another monitor or another space, since its weights read that monitor's
verdicts in that space. A run folder holds `last.zip` (resumed from), `checkpoints/` (`cloned.zip`: the warm
start before any PPO update), one SB3 monitor CSV per worker and `learning_curve.png`.
"""

from __future__ import annotations

import csv
import json
import os
import tempfile
import time
import zipfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policies.baselines import Policy, Rule
from policies.learned import monitor_record

META = "fino_twin.json"
"""The member of a checkpoint's zip that binds it to its monitor and spaces."""
LOG_KEYS = ("success", "stopped", "retries")
"""`info` entries of an episode's end that the monitor CSVs log beside SB3's return and length."""


def _sb3():
    try:
        import stable_baselines3
    except ImportError:
        raise ImportError(
            "PPO needs stable-baselines3: pip install -e '.[rl]' (torch==2.13.0 first on a CPU-only machine)"
        ) from None
    return stable_baselines3


@dataclass
class PPOConfig:
    """Training PPO in the recovery env (`fino-twin train-policy --algo ppo`)."""

    out: Path
    """Run folder: `last.zip`, `checkpoints/`, `monitor/`, `learning_curve.png`, `summary.json`."""
    monitor: Path | None
    """The monitor checkpoint in the loop (its verdict is the observation)."""
    steps: int = 50_000
    """Env steps (decisions, over all workers) to train to; a resumed run trains on up to this."""
    workers: int = 2
    """SubprocVecEnv workers; worker i's env is seeded `seed * 1_000_000 + i` at its first reset."""
    seed: int = 1
    mix: str = "paper"
    task: str = "mix"
    env: dict = field(default_factory=dict)
    """EnvConfig fields to override."""
    n_steps: int = 256
    """Decisions per worker between updates."""
    batch_size: int = 128
    epochs: int = 10
    learning_rate: float = 3e-4
    gamma: float = 0.99
    ent_coef: float = 0.01
    bc_episodes: int = 0
    """Rule-policy episodes to clone before PPO starts (0: no warm start)."""
    bc_epochs: int = 20
    checkpoint_every: int = 10_000
    """Env steps between kept checkpoints."""
    progress: bool = True

    def check(self) -> None:
        for name in ("steps", "workers", "n_steps", "batch_size", "epochs", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPO {name} must be >= 1, got {getattr(self, name)}")
        if self.bc_episodes < 0:
            raise ValueError(f"PPO bc_episodes must be >= 0, got {self.bc_episodes}")

    def env_overrides(self) -> dict:
        return {
            **({"task": self.task} if self.task != "mix" else {}),
            "mix": self.mix,
            "monitor": None if self.monitor is None else str(self.monitor),
            "obs_mode": "state",
            **self.env,
        }


# --- the binding of a checkpoint ------------------------------------------------------------------------------


def space_record(env) -> dict:
    """The spaces a policy was trained in, as comparable text."""
    return {"observation_space": repr(env.observation_space), "action_space": repr(env.action_space)}


def binding(monitor: str | Path | None, env) -> dict:
    """What a checkpoint must match to be used: the monitor (file name and SHA-256) and the spaces."""
    return {"monitor": None if monitor is None else monitor_record(monitor), **space_record(env)}


def check_binding(path: Path, meta: dict, monitor: str | Path | None, env) -> None:
    """A ValueError naming `path` if it was trained with another monitor or in other spaces than `env`'s."""
    want = binding(monitor, env)

    def named(record: dict | None) -> str:
        return f"{record['file']} (sha256 {record['sha256'][:12]})" if record else "no monitor"

    if (meta.get("monitor") or {}).get("sha256") != (want["monitor"] or {}).get("sha256"):
        raise ValueError(
            f"PPO checkpoint {path} was trained with {named(meta.get('monitor'))}, not {named(want['monitor'])}: "
            "its weights read another monitor's verdicts; train it again"
        )
    for key in ("observation_space", "action_space"):
        if meta.get(key) != want[key]:
            raise ValueError(f"PPO checkpoint {path} was trained in another {key.replace('_', ' ')}: {meta.get(key)}")


def read_meta(path: str | Path) -> dict:
    """The binding record of a checkpoint (a ValueError naming it if it has none)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"PPO checkpoint {path} does not exist")
    try:
        with zipfile.ZipFile(path) as archive:
            return json.loads(archive.read(META))
    except (zipfile.BadZipFile, KeyError, json.JSONDecodeError):
        raise ValueError(f"{path} is not a fino-twin PPO checkpoint (no {META} in an SB3 zip)") from None


def save_checkpoint(model, path: Path, meta: dict) -> None:
    """SB3's zip with the binding record added, written atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".zip", dir=path.parent)
    os.close(fd)
    try:
        model.save(tmp)
        with zipfile.ZipFile(tmp, "a") as archive:
            archive.writestr(META, json.dumps({**meta, "num_timesteps": int(model.num_timesteps)}, indent=1))
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


# --- the policy, for recover ----------------------------------------------------------------------------------


class PPOPolicy(Policy):
    """A trained PPO checkpoint, acting deterministically (its most probable action)."""

    name = "ppo"
    _loaded: dict[tuple, "PPOPolicy"] = {}

    def __init__(self, path: str | Path, monitor: str | Path | None, env) -> None:
        self.path = Path(path)
        self.meta = read_meta(self.path)
        check_binding(self.path, self.meta, monitor, env)
        self.model = _sb3().PPO.load(self.path, device="cpu")

    @classmethod
    def cached(cls, path: str | Path, env) -> "PPOPolicy":
        """The checkpoint for `env` (a BaxterRecoveryEnv: its monitor and spaces), loaded once per process."""
        key = (str(path), env.config.monitor, *space_record(env).values())
        if key not in cls._loaded:
            cls._loaded[key] = cls(path, env.config.monitor, env)
        return cls._loaded[key]

    def act(self, obs: dict) -> int:
        action, _ = self.model.predict(obs, deterministic=True)
        return int(action)


# --- training -------------------------------------------------------------------------------------------------


def _make_env(overrides: dict, log: Path, index: int):
    def make():
        os.environ["OMP_NUM_THREADS"] = "1"
        import torch
        from stable_baselines3.common.monitor import Monitor

        from policies.env import BaxterRecoveryEnv

        torch.set_num_threads(1)
        env = BaxterRecoveryEnv(**overrides)
        path = log / str(index)
        fresh = not path.with_suffix(".monitor.csv").exists()  # SB3 writes the header only to a file it starts
        return Monitor(env, str(path), info_keywords=LOG_KEYS, override_existing=fresh)

    return make


def _clone_rule(model, vec_env, episodes: int, epochs: int, seed: int) -> dict:
    """Behaviour cloning: the rule policy plays `episodes` episodes in `vec_env`; the policy network is fitted
    to its actions (cross-entropy) for `epochs` passes. The value head is left to PPO."""
    import torch

    rules = [Rule() for _ in range(vec_env.num_envs)]
    observations, actions, done = [], [], np.zeros(vec_env.num_envs, dtype=int)
    obs = vec_env.reset()
    while done.sum() < episodes:
        act = np.array([rule.act({k: v[i] for k, v in obs.items()}) for i, rule in enumerate(rules)])
        observations.append(obs)
        actions.append(act)
        obs, _, dones, _ = vec_env.step(act)
        for i in np.flatnonzero(dones):
            rules[i].reset()
            done[i] += 1
    batch = {k: np.concatenate([o[k] for o in observations]) for k in observations[0]}
    target = torch.as_tensor(np.concatenate(actions))
    policy = model.policy
    optimiser = torch.optim.Adam(policy.parameters(), lr=1e-3)
    generator = np.random.default_rng(seed)
    tensors = {k: torch.as_tensor(v) for k, v in batch.items()}
    losses = []
    for _ in range(epochs):
        order = generator.permutation(len(target))
        for start in range(0, len(order), 256):
            idx = torch.as_tensor(order[start : start + 256])
            _, log_prob, _ = policy.evaluate_actions({k: v[idx] for k, v in tensors.items()}, target[idx])
            loss = -log_prob.mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
        losses.append(loss.item())
    with torch.no_grad():
        predicted = policy.get_distribution(tensors).distribution.probs.argmax(-1)
    return {
        "episodes": int(done.sum()),
        "worker_episodes": done.tolist(),  # the first rows of each worker's monitor CSV are the rule's
        "decisions": int(len(target)),
        "loss": [round(v, 4) for v in losses],
        "agreement": round(float((predicted == target).float().mean()), 4),
    }


def train_ppo(cfg: PPOConfig) -> dict:
    """Train (or resume) PPO; returns the summary also written to `out/summary.json`."""
    cfg.check()
    sb3 = _sb3()
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    from policies.env import BaxterRecoveryEnv

    overrides = cfg.env_overrides()
    probe = BaxterRecoveryEnv(**overrides)  # a bad checkpoint or field is refused here, before any worker starts
    bound = {**binding(cfg.monitor, probe), "env": overrides, "config": _jsonable(asdict(cfg))}
    probe.close()
    out = Path(cfg.out)
    last = out / "last.zip"
    if last.exists():
        check_binding(last, read_meta(last), cfg.monitor, probe)
    log = out / "monitor"
    log.mkdir(parents=True, exist_ok=True)
    set_random_seed(cfg.seed)
    makers = [_make_env(overrides, log, i) for i in range(cfg.workers)]
    vec_env = SubprocVecEnv(makers, start_method="spawn") if cfg.workers > 1 else DummyVecEnv(makers)
    started = time.perf_counter()
    bc = None
    try:
        if last.exists():
            model = sb3.PPO.load(last, env=vec_env, device="cpu")
        else:
            model = sb3.PPO(
                "MultiInputPolicy",
                vec_env,
                n_steps=cfg.n_steps,
                batch_size=cfg.batch_size,
                n_epochs=cfg.epochs,
                learning_rate=cfg.learning_rate,
                gamma=cfg.gamma,
                ent_coef=cfg.ent_coef,
                seed=cfg.seed,
                device="cpu",
                verbose=0,
            )
            if cfg.bc_episodes:  # its episodes: seeds seed * 1e6 + 900_000 + worker, then each env's stream
                vec_env.seed(cfg.seed * 1_000_000 + 900_000)
                bc = _clone_rule(model, vec_env, cfg.bc_episodes, cfg.bc_epochs, cfg.seed)
                save_checkpoint(model, out / "checkpoints" / "cloned.zip", {**bound, "behaviour_cloning": bc})
            save_checkpoint(model, last, {**bound, "behaviour_cloning": bc})
        bc = read_meta(last).get("behaviour_cloning")
        # Worker i's first reset: seed * 1e6 + steps done + i (PPO's own seeding gave seed + i); then its stream.
        vec_env.seed(cfg.seed * 1_000_000 + model.num_timesteps)
        model._last_obs = None  # so that learn() resets with those seeds
        resumed_at = model.num_timesteps

        bar = tqdm(total=cfg.steps, initial=model.num_timesteps, desc="ppo", unit="step", disable=not cfg.progress)

        class Keep(BaseCallback):
            """After every update, `last.zip` (what a resumed run starts from); every `checkpoint_every` steps a
            checkpoint kept in `checkpoints/`."""

            def _on_step(self) -> bool:
                bar.update(self.model.num_timesteps - bar.n)
                return True

            def _on_rollout_start(self) -> None:  # the previous rollout's update is done
                steps = self.model.num_timesteps
                if steps == resumed_at:
                    return
                save_checkpoint(self.model, last, {**bound, "behaviour_cloning": bc})
                if steps // cfg.checkpoint_every > (steps - cfg.n_steps * cfg.workers) // cfg.checkpoint_every:
                    keep = out / "checkpoints" / f"ppo_{steps}.zip"
                    save_checkpoint(self.model, keep, {**bound, "behaviour_cloning": bc})

        remaining = cfg.steps - model.num_timesteps
        if remaining > 0:
            model.learn(remaining, callback=Keep(), reset_num_timesteps=False, progress_bar=False)
        bar.close()
        save_checkpoint(model, last, {**bound, "behaviour_cloning": bc})
    finally:
        vec_env.close()
    curve = learning_curve(log, (bc or {}).get("worker_episodes"))
    plot = plot_learning_curve(curve, out / "learning_curve.png")
    summary = {
        "out": str(last),
        "steps": int(model.num_timesteps),
        "episodes": len(curve["steps"]),
        "seconds": round(time.perf_counter() - started, 1),
        "behaviour_cloning": bc,
        "last_100": _tail(curve, 100),
        "plot": str(plot),
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


def _jsonable(value):
    return json.loads(json.dumps(value, default=str))


# --- the learning curve ---------------------------------------------------------------------------------------


def learning_curve(log: Path, skip: list[int] | None = None) -> dict:
    """Every finished episode of the monitor CSVs in `log`, ordered by the env steps (over all workers) at its
    end: the vector env steps its workers in lockstep, so that is the workers times the steps its own worker
    had run (SB3's wall-clock column restarts on a resumed run). `skip[i]`: worker i's first episodes that are
    not PPO's (the behaviour cloning's). Returns steps, return and task success."""
    files = sorted(Path(log).glob("*.monitor.csv"))
    rows = []
    for i, path in enumerate(files):
        with open(path) as f:
            next(f)  # SB3's JSON header line
            worker = list(csv.DictReader(f))[skip[i] if skip else 0 :]
        steps = np.cumsum([int(r["l"]) for r in worker]) * len(files)
        rows += [(int(n), float(r["r"]), r["success"] == "True") for n, r in zip(steps, worker)]
    rows.sort(key=lambda row: row[0])
    return {"steps": [r[0] for r in rows], "return": [r[1] for r in rows], "success": [r[2] for r in rows]}


def _tail(curve: dict, n: int) -> dict:
    k = min(n, len(curve["steps"]))
    if k == 0:
        return {"episodes": 0}
    return {
        "episodes": k,
        "mean_return": round(float(np.mean(curve["return"][-k:])), 3),
        "success": round(float(np.mean(curve["success"][-k:])), 3),
    }


def plot_learning_curve(curve: dict, path: Path, window: int = 50) -> Path:
    """Episode return and task success (running means over `window` episodes) against env steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    steps = np.asarray(curve["steps"])
    for ax, key, label in ((axes[0], "return", "episode return"), (axes[1], "success", "task success")):
        values = np.asarray(curve[key], dtype=float)
        ax.plot(steps, values, ".", ms=2, alpha=0.3, color="grey")
        if len(values) >= 1:
            k = min(window, len(values))
            running = np.convolve(values, np.ones(k) / k, mode="valid")
            ax.plot(steps[k - 1 :], running, color="C0", label=f"mean of {k}")
            ax.legend(loc="lower right")
        ax.set_ylabel(label)
    axes[1].set_xlabel("env steps (decisions)")
    fig.suptitle("PPO in fino_twin/BaxterRecovery-v0")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
