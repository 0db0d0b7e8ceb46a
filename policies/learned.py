"""The learned recovery policy: a tabular action-value function on a discretised observation of the recovery
env, learned by every-visit Monte Carlo control with epsilon-greedy exploration (Sutton and Barto, 5.4;
the learning itself: `policies.training`).

Tabular, not PPO: an episode of the closed loop costs seconds of wall time (physics, rendering and the
monitor), so the 1e5+ steps a PPO learner needs are out of reach, while a table over about a hundred visited
states learns from tens of episodes; stable-baselines3 is also not a dependency. Monte Carlo returns, not
one-step Q-learning: an episode is ~25 decisions with the reward at its end, which one-step updates carry back
one decision per visit (measured: docs/experiments.md, Closed loop).

State: (action, phase, failure-probability bin, the action's most likely failure type, can_retry), read from
the observation alone (never from the oracle), and with a rule base the rule's proposal for the decision: the
rule's patience makes its action depend on more than one observation, and a table that mixed the returns of
its continues and its reactions in one state could neither copy it nor improve on it. Where the table knows
too little the policy follows its base: the `rule` policy (the default, so that learning improves on the rule
where the returns say so) or continue (`base="none"`). It overrules the base only with an action tried
`min_visits` times whose mean return beats the base's by `confidence` standard errors (safe policy
improvement: plain greedy choice overruled the rule on a few lucky returns; docs/experiments.md). The file is
JSON: the values, their spread, the visit counts, the discretisation, the base and how it was trained (written
atomically)."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np

from monitor.fileio import atomic_write, file_sha256
from policies import LEARNED_BASES as BASES
from policies.baselines import Policy, Rule
from policies.env_config import ACTION_NAMES, CONTINUE, PHASES
from twin.labels import ACTIONS, LABELS, possible_labels

FORMAT = "fino-twin/q-table"
VERSION = 2
"""Version 2: states carry the base's proposal, and each action its returns' spread (`m2`)."""
P_FAIL_BINS = (0.2, 0.4, 0.6, 0.8)
"""Edges of the failure-probability (1 - p(success)) bins."""


def monitor_record(path: str | Path) -> dict:
    """How a table names the monitor it was learned with: file name and SHA-256 (a table fits one monitor's
    verdicts; no path of the machine that learned it)."""
    path = Path(path)
    return {"file": path.name, "sha256": file_sha256(path)}


def learned_with(table: "QPolicy", monitor: str | Path) -> bool | None:
    """Whether `table` was learned with `monitor` (None: the table does not say)."""
    record = table.meta.get("monitor")
    if not isinstance(record, dict) or "sha256" not in record:
        return None
    return record["sha256"] == monitor_record(monitor)["sha256"]


def state_key(obs: dict, proposal: int | None = None) -> str:
    """The discretised observation, as the table's key; with the base policy's `proposal` for this decision
    appended (a rule-based table: the rule's patience makes its action more than the observation says)."""
    probs = np.asarray(obs["probs"], dtype=float)
    action = ACTIONS[int(obs["action_id"])]
    kinds = [label for label in possible_labels(action) if label != "success"]
    kind = max(kinds, key=lambda label: probs[LABELS.index(label)])
    p_fail = int(np.searchsorted(P_FAIL_BINS, 1.0 - probs[0], side="right"))
    key = f"{action}|{PHASES[int(obs['phase'])]}|{p_fail}|{kind}|{int(obs['can_retry'])}"
    return key if proposal is None else f"{key}|{ACTION_NAMES[proposal]}"


class QPolicy(Policy):
    """Greedy on a Q-table, overruling its base only where the table is sure (see `best`); `epsilon` > 0
    explores uniformly at random."""

    name = "learned"

    def __init__(
        self,
        q: dict[str, list[float]] | None = None,
        n: dict[str, list[int]] | None = None,
        meta: dict | None = None,
        epsilon: float = 0.0,
        seed: int | None = None,
        m2: dict[str, list[float]] | None = None,
    ) -> None:
        self.q = q if q is not None else {}
        """State -> mean return of each action."""
        self.n = n if n is not None else {}
        """State -> how often each action was tried there."""
        self.m2 = m2 if m2 is not None else {}
        """State -> sum of squared deviations of each action's returns from their mean (Welford)."""
        self.meta = meta or {}
        self.epsilon = epsilon
        self.rng = random.Random(seed)
        base = self.meta.get("base", "none")
        if base not in BASES:
            raise ValueError(f"learned policy base {base!r} unknown; valid: {', '.join(BASES)}")
        self.base = Rule() if base == "rule" else None
        """The policy followed where the table knows too little (None: continue)."""
        self.min_visits = int(self.meta.get("min_visits", 1))
        """Tries of an action in a state before its value counts."""
        self.confidence = float(self.meta.get("confidence", 0.0))
        """Standard errors by which an action's mean return must beat the base's to overrule it."""
        self.state: str | None = None
        """The table's key of the last decision `act` made."""

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        if seed is not None:
            self.rng.seed(seed)
        if self.base is not None:
            self.base.reset(seed)

    def act(self, obs: dict) -> int:
        if self.base is not None:  # every decision: the rule counts
            default = self.base.act(obs)
            self.state = state_key(obs, default)
        else:
            default, self.state = CONTINUE, state_key(obs)
        if self.epsilon and self.rng.random() < self.epsilon:
            return self.rng.randrange(len(ACTION_NAMES))
        return self.best(self.state, default)

    def best(self, state: str, default: int = CONTINUE) -> int:
        """The action of highest mean return in `state` among those tried `min_visits` times, if it beats
        `default`'s by `confidence` standard errors of the difference; else `default` (also where `default`
        itself was tried fewer times: the table does not know it well enough to beat it). Deviating from the
        base only where the data say so is safe policy improvement (Laroche et al. 2019, SPIBB): with a
        few noisy returns per state, plain greedy choice overrules a good base by chance."""
        q, n = self.q.get(state), self.n.get(state)
        if q is None or n[default] < self.min_visits:
            return default
        known = [a for a in range(len(ACTION_NAMES)) if n[a] >= self.min_visits]
        challenger = max(known, key=lambda a: (q[a], a == default))
        if challenger == default or q[challenger] - q[default] <= self.confidence * self._stderr(
            state, challenger, default
        ):
            return default
        return challenger

    def _stderr(self, state: str, a: int, b: int) -> float:
        """Standard error of the difference of two actions' mean returns (0 with a single try of either)."""
        n, m2 = self.n[state], self.m2.get(state)
        if m2 is None or min(n[a], n[b]) < 2:
            return 0.0
        return float(np.sqrt(m2[a] / (n[a] - 1) / n[a] + m2[b] / (n[b] - 1) / n[b]))

    def update(self, episode: list[tuple[str, int, float]], gamma: float) -> None:
        """Every-visit Monte Carlo: each (state, action) of an episode's [(state, action, reward)] moves its value
        to the running mean of the discounted returns that followed it (and its running variance along)."""
        ret = 0.0
        width = len(ACTION_NAMES)
        for state, action, reward in reversed(episode):
            ret = reward + gamma * ret
            q = self.q.setdefault(state, [0.0] * width)
            n = self.n.setdefault(state, [0] * width)
            m2 = self.m2.setdefault(state, [0.0] * width)
            n[action] += 1
            delta = ret - q[action]
            q[action] += delta / n[action]
            m2[action] += delta * (ret - q[action])

    def save(self, path: str | Path) -> None:
        payload = {
            "format": FORMAT,
            "version": VERSION,
            "bins": list(P_FAIL_BINS),
            "actions": list(ACTION_NAMES),
            "meta": self.meta,
            "q": {k: [round(v, 6) for v in q] for k, q in sorted(self.q.items())},
            "n": dict(sorted(self.n.items())),
            "m2": {k: [round(v, 6) for v in self.m2.get(k, [0.0] * len(ACTION_NAMES))] for k in sorted(self.q)},
        }
        atomic_write(Path(path), json.dumps(payload, indent=1) + "\n")

    @classmethod
    def load(cls, path: str | Path) -> "QPolicy":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"learned policy {path} does not exist (fino-twin train-policy writes one)")
        try:
            payload = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"learned policy {path} is not JSON: {exc}") from None
        if not isinstance(payload, dict) or payload.get("format") != FORMAT:
            raise ValueError(f"{path} is not a learned recovery policy (no format tag {FORMAT!r})")
        if payload.get("version") != VERSION:
            raise ValueError(
                f"learned policy {path} has format version {payload.get('version')}, this fino-twin "
                f"reads version {VERSION} (its states carry the base's proposal); train it again"
            )
        if list(payload.get("bins", [])) != list(P_FAIL_BINS) or list(payload.get("actions", [])) != list(ACTION_NAMES):
            raise ValueError(
                f"learned policy {path} was made with other bins or actions "
                f"({payload.get('bins')}, {payload.get('actions')}); train it again"
            )
        q, n, m2 = payload.get("q"), payload.get("n"), payload.get("m2")
        width = len(ACTION_NAMES)
        if not all(isinstance(t, dict) and t.keys() == q.keys() for t in (q, n, m2)) or any(
            not isinstance(v, list) or len(v) != width for v in (*q.values(), *n.values(), *m2.values())
        ):
            raise ValueError(
                f"learned policy {path}: 'q', 'n' and 'm2' must map the same states to {width} numbers each"
            )
        return cls(
            {k: [float(v) for v in vs] for k, vs in q.items()},
            {k: [int(v) for v in vs] for k, vs in n.items()},
            payload.get("meta", {}),
            m2={k: [float(v) for v in vs] for k, vs in m2.items()},
        )
