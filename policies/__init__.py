"""fino-twin's closed loop: where the twin and the monitor meet (recovery env, policies, CLI).

Importing `policies` is cheap (the CLI imports it); the environments are registered with gymnasium when
`policies.env` is imported:

    import gymnasium as gym
    import policies.env  # registers fino_twin/BaxterRecovery-v0 and fino_twin/BaxterCompound-v0

    env = gym.make("fino_twin/BaxterRecovery-v0", monitor="policies/assets/monitor.pt")
"""

from __future__ import annotations

from twin.labels import ACTIONS

POLICIES = ("open_loop", "rule", "oracle", "learned", "ppo")
"""The recovery policies (policies.baselines, policies.learned, policies.ppo: named `ppo:FILE` on the command
line, with its checkpoint)."""
ALGOS = ("table", "ppo")
"""How `train-policy` learns: the tabular Monte Carlo table (policies.training) or PPO (policies.ppo)."""
LEARNED_BASES = ("rule", "none")
"""What a learned policy does where its table knows too little: the rule policy's action, or continue."""
TASKS = ("mix", *ACTIONS, "compound")
"""What an episode is: one action drawn from the mix, one given action, or the compound sequence."""

ENV_IDS = {
    "fino_twin/BaxterRecovery-v0": {},
    "fino_twin/BaxterCompound-v0": {"task": "compound"},
}
"""Registered environment ids -> the EnvConfig fields they set (the rest: EnvConfig's defaults)."""


def register_envs() -> None:
    """Register every id of ENV_IDS with gymnasium (idempotent)."""
    import gymnasium

    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id, entry_point="policies.env:BaxterRecoveryEnv", kwargs=dict(kwargs), disable_env_checker=False
            )
