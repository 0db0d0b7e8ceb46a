"""`fino_twin/BaxterRecovery-v0`: Baxter executes tabletop actions while a FINO-Net monitor watches, and a
recovery policy decides every decision interval whether to continue, stop or retry.

Task
    One action of the paper (push, pick_place, pour, put_in_container, stack_tower), or the compound
    sequence pour -> put_in_container -> push (`task="compound"`; each action in its own twin scene, since
    a twin scene holds one action). The robot runs the scripted primitive; every `decision_interval_s` of
    simulated time the streaming monitor is fed the head camera's frames and the microphone's audio of the
    interval and the observation carries its verdict.
Actions (Discrete(3))
    0 continue; 1 stop: abort into the safe retreat (brake, level the gripper, go home), the action ends
    there; 2 retry: stop, retreat, set a held object back down where it stood, perceive again and execute
    the action again (the injected fault persists with probability `fault_persist_prob`, else the nominal
    perception and parameters are used). A retry the scene does not allow (`can_retry` 0: a pour with the
    cup in the gripper, a tipped object, no retries left) acts as a stop.
    In the corrective env (`corrective=True`) the action is {"decision": Discrete(3), "correction": Box(3)}: a
    retry with a correction repeats the last attempt's plan moved by it (dx, dy the aim, dz a grasp's height or
    a push's contact), following the object where the failed attempt moved it (the head camera's perception
    step before and after); `seen_offset` in the observation and `look()` say what the camera saw.
Randomisations
    From the env's seed (`reset(seed=)`): the action and the outcome asked for (the generator's mix: paper
    or balanced), the injected cause and its parameters, the scene, the domain (colours, light, sizes,
    sensor noise), whether a fault persists on each retry.
Success
    Per action, judged by the outcome oracle on the final attempt: the attempt itself neither failed nor
    did damage (a recovered miss or collision counts; what earlier attempts did is damage). A pour stopped
    with the target full and nothing spilled is the oracle's success (an overflow that never happened).
    The compound task succeeds when all its actions do.
Failures
    The paper's: collision, miss, overflow, spill, overturn (Table II decides which an action can show).
    `info` carries the oracle's label of the whole episode (earlier attempts included), the injected cause,
    the damage terms, the failure onset and the first time the monitor's failure probability passed
    `detect_threshold`.

The reward comes from the oracle only, never from the monitor (weights in `EnvConfig`).
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from monitor.checkpoint import load_checkpoint
from monitor.features import FeatureConfig
from monitor.link import MonitorLink
from policies import ENV_IDS, register_envs
from policies.action_run import (
    NOMINAL_DURATION_S,
    ActionRun,
    can_retry,
    held_object,
    oracle_view,
    phase,
    progress,
)
from policies.correction import (
    followed_by_camera,
    parse_action,
    record_correction,
    robot_view,
    see,
    seen_offset,
    true_offset,
)
from policies.env_config import (
    ACTION_NAMES,
    CONTINUE,
    DEFAULT_LEARNED,
    DEFAULT_MONITOR,
    DEFAULT_REFLEX,
    OBS_MODES,
    PHASES,
    RETRY,
    SENSORS,
    STOP,
    EnvConfig,
    env_config,
)
from policies.reward import damage_terms, total_damage
from twin.audio import Microphone
from twin.bullet import pybullet
from twin.camera import CameraConfig, HeadCamera
from twin.domain import Domain, sample_domain
from twin.execution import Execution
from twin.failures import sample_failure
from twin.generate import mix_weights
from twin.kinematics import IKError
from twin.labels import ACTIONS, LABELS, TABLE_II, check_action, possible_labels
from twin.materials import MaterialMap
from twin.oracle import OutcomeOracle
from twin.primitives import Primitive, PutBack
from twin.reflex import Reflex, Thresholds, check_thresholds

COMPOUND = ("pour", "put_in_container", "push")
"""The paper's compound scenario, in order."""

__all__ = [  # what the env's users import from here (the config and vocabulary live in policies.env_config)
    "ACTION_NAMES",
    "COMPOUND",
    "CONTINUE",
    "DEFAULT_LEARNED",
    "DEFAULT_MONITOR",
    "OBS_MODES",
    "PHASES",
    "RETRY",
    "SENSORS",
    "STOP",
    "BaxterRecoveryEnv",
    "EnvConfig",
    "MonitorLink",
    "env_config",
    "make_env",
]


def make_env(env_id: str = "fino_twin/BaxterRecovery-v0", **kwargs) -> gym.Env:
    """`gymnasium.make` for this package's ids; an unknown id is answered with the valid ones."""
    if env_id not in ENV_IDS:
        raise ValueError(f"unknown environment id {env_id!r}; valid: {', '.join(ENV_IDS)}")
    return gym.make(env_id, **kwargs)


class BaxterRecoveryEnv(gym.Env):
    """See the module docstring. `peek()` reveals the oracle's live evidence (for the oracle policy only)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 10}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None, **overrides) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.config = cfg = env_config(config, **overrides)
        self.render_mode = render_mode
        self.execution_config = dataclasses.replace(
            cfg.execution,
            gui=render_mode == "human",
            max_duration_s=cfg.execution.max_duration_s * (1 + cfg.max_retries),
        )  # every attempt gets its budget
        checkpoint, hand = None, {}
        if cfg.monitor is not None:
            checkpoint = load_checkpoint(cfg.monitor)
            features = FeatureConfig.from_dict(checkpoint.features)
            size = cfg.camera_size or features.camera_size
            if features.hand_window_px:  # the window around the gripper, rendered as in its training data
                hand = {"hand_window_px": features.hand_window_px}
                if features.hand_source_size:
                    hand["hand_size"] = features.hand_source_size
        else:
            size = cfg.camera_size or 64
        self.camera_config = CameraConfig(size=(size, size), rate_hz=cfg.camera_rate_hz, **hand)
        self.monitor: MonitorLink | None = None
        if checkpoint is not None:  # checked against the sensors before any episode runs
            camera = self.camera_config
            self.monitor = MonitorLink(
                checkpoint,
                cfg.monitor,
                camera.size,
                camera.render_region,
                camera.render_size,
                cfg.sensors == "rgbda",
                cfg.audio.sample_rate,
                cfg.monitor_threads,
            )
        self.reflex: Thresholds | None = self._reflex_thresholds() if cfg.reflex else None
        self.audio_samples = round(cfg.decision_interval_s * cfg.audio.sample_rate)
        self.action_space = self._action_space()
        self.observation_space = self._observation_space()
        self.runs: list[ActionRun] = []
        self.recording: list[tuple[float, np.ndarray, np.ndarray]] = []
        """(episode time, rgb, probs) of every head-camera frame of the episode when `config.record`."""
        self._plan: list[tuple[str, str]] = []
        self._k = 0
        self._probs = _no_verdict()
        self._interval_audio: list[np.ndarray] = []
        self._time_s = 0.0
        self._damage_cost = 0.0

    def _reflex_thresholds(self) -> Thresholds:
        """The reflex's calibration, with the signals asked for; refused where the env lacks the sense."""
        cfg = self.config
        thresholds = check_thresholds(Thresholds.load(cfg.reflex_calibration or DEFAULT_REFLEX, cfg.reflex_signals))
        if "audio" in thresholds.config.signals and cfg.sensors != "rgbda":
            raise ValueError(
                f"the reflex listens (signals {', '.join(thresholds.config.signals)}) but EnvConfig.sensors is "
                f"{cfg.sensors!r}, without a microphone; set reflex_signals=('torque',) or sensors='rgbda'"
            )
        return thresholds

    # --- spaces ------------------------------------------------------------------------------------------------
    def _action_space(self) -> spaces.Space:
        decision = spaces.Discrete(len(ACTION_NAMES))
        if not self.config.corrective:
            return decision
        bound = np.asarray(self.config.correction_bound_m, np.float32)
        return spaces.Dict({"decision": decision, "correction": spaces.Box(-bound, bound, (3,), np.float32)})

    def _observation_space(self) -> spaces.Dict:
        cfg = self.config
        obs = {
            "probs": spaces.Box(0.0, 1.0, (len(LABELS),), np.float32),
            "action_id": spaces.Discrete(len(ACTIONS)),
            "phase": spaces.Discrete(len(PHASES)),
            "progress": spaces.Box(0.0, 1.0, (1,), np.float32),
            "retries": spaces.Discrete(cfg.max_retries + 1),
            "can_retry": spaces.Discrete(2),
        }
        if cfg.reflex:
            obs["reflex"] = spaces.Discrete(2)
        if cfg.corrective:
            obs["seen_offset"] = spaces.Box(-1.0, 1.0, (3,), np.float32)
        if cfg.obs_mode == "sensors":
            w, h = self.camera_config.size
            obs["rgb"] = spaces.Box(0, 255, (h, w, 3), np.uint8)
            obs["depth"] = spaces.Box(0, np.iinfo(np.uint16).max, (h, w), np.uint16)
            if cfg.sensors == "rgbda":
                obs["audio"] = spaces.Box(-1.0, 1.0, (self.audio_samples,), np.float32)
        return spaces.Dict(obs)

    # --- the gymnasium API -------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._close_runs()
        self._plan = self._draw_plan(options or {})
        self._k = 0
        self._time_s = 0.0
        self._damage_cost = 0.0
        self._interval_audio = []
        self.recording = []
        self._start_action()
        return self._observation(), self._info()

    def step(self, action):
        action, correction = parse_action(action, self.action_space, self.config.corrective)
        if not self.runs or self.runs[-1].ended:
            raise RuntimeError("step() after the episode ended; call reset()")
        run = self.runs[-1]
        reward = 0.0
        before = self._time_s
        if action == RETRY and not can_retry(run, self.config.max_retries):
            run.retry_refused = True
            action = STOP
        if action == CONTINUE:
            self._advance(run, self.config.decision_interval_s, feed=True)
        elif action == STOP:
            run.stopped = True
            run.execution.primitive.request_stop()
            self._advance(run, np.inf, feed=False)
        elif self._retry(run, record_correction(run, correction, self.config.correction_bound_m, self._time_s)):
            reward -= self.config.retry_cost
        else:  # the retry could not be set up: the action ends as stopped, where the arm is
            run.stopped = run.retry_refused = True
            self._advance(run, np.inf, feed=False)
        terminated = truncated = False
        if run.execution.done:
            reward += self._end_action(run, finished=True)
            terminated = self._k + 1 >= len(self._plan)
            if not terminated:  # the next action of the sequence, in its own scene (one GUI window at a time)
                run.execution.close()
                self._k += 1
                self._start_action()
        if not terminated and self._time_s >= self.config.time_limit_s - 1e-9:
            truncated = True
            self._end_action(self.runs[-1], finished=False)
        reward -= self.config.time_cost * (self._time_s - before)
        damage_cost = self._total_damage_cost()
        reward -= damage_cost - self._damage_cost
        self._damage_cost = damage_cost
        if self.render_mode == "human":
            self.render()
        return self._observation(), float(reward), terminated, truncated, self._info(over=terminated or truncated)

    def render(self):
        if self.render_mode == "rgb_array":
            return self._third_person_view()
        return None  # human: the PyBullet GUI shows the world itself

    def close(self) -> None:
        self._close_runs()

    # --- the oracle's view (for the oracle policy, never for the reward's sake) --------------------------------
    def peek(self) -> dict:
        """The live evidence of the current attempt (`policies.action_run.oracle_view`), for the oracle policy;
        in the corrective env also `true_offset`, the correction that would move the last plan onto the object
        where it really stood when the attempt began (a retry follows it from there)."""
        run = self.runs[-1]
        evidence = oracle_view(run, self.config.max_retries)
        if self.config.corrective:
            evidence["true_offset"] = true_offset(run).tolist()
        return evidence

    # --- the robot's own view (for hand-written policies: no simulator state) ----------------------------------
    def look(self) -> dict:
        """What the robot knows of the current attempt beyond the observation: its plan (where it put the object,
        the object's top, a push's contact height), where the gripper was when the manipulation began (forward
        kinematics; None before), and the object as the head camera saw it before the attempt (`twin.perception`;
        None: not found). `offset`: the correction that would move the plan onto what was seen (zeros unseen)."""
        if not self.config.corrective:
            raise RuntimeError("look() is the corrective env's (EnvConfig.corrective)")
        return robot_view(self.runs[-1])

    def _note_contacts(self, run: ActionRun) -> None:
        """Remember the secondaries the robot, or an object it handles, touches now (the attempt's collisions)."""
        execution = run.execution
        world, client = execution.world, execution.world.client
        movers = [execution.robot.id] + [world.body(name) for name in execution.scene.primaries]
        for name in execution.scene.secondary:
            if name not in run.touched and any(
                client.getContactPoints(bodyA=m, bodyB=world.body(name)) for m in movers
            ):
                run.touched[name] = world.time_s

    # --- episodes ----------------------------------------------------------------------------------------------
    def _draw_plan(self, options: dict) -> list[tuple[str, str]]:
        """[(action, intended outcome)] of the episode: from `options` ("action", "intended", or "tasks") or drawn."""
        unknown = sorted(set(options) - {"action", "intended", "tasks"})
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: action, intended, tasks")
        task = self.config.task
        if "tasks" in options:
            plan = [(check_action(a), i) for a, i in options["tasks"]]
        elif "action" in options or task not in ("mix", "compound"):
            action = check_action(options.get("action", task))
            plan = [(action, options.get("intended") or self._draw_outcome(action))]
        elif task == "compound":
            plan = [(a, self._draw_outcome(a)) for a in COMPOUND]
        else:
            action, intended = self._draw(mix_weights(self.config.mix))
            plan = [(action, options.get("intended", intended))]
        for action, intended in plan:
            if intended not in TABLE_II[action]:
                raise ValueError(
                    f"{action} cannot be asked for {intended!r}; Table II has {', '.join(TABLE_II[action])}"
                )
        return plan

    def _draw_outcome(self, action: str) -> str:
        return self._draw(mix_weights(self.config.mix, (action,)))[1]

    def _draw(self, weights: dict[tuple[str, str], float]) -> tuple[str, str]:
        """One (action, outcome) pair, drawn with the mix's shares from the env's generator."""
        pairs = list(weights)
        return pairs[int(self.np_random.choice(len(pairs), p=np.array(list(weights.values()))))]

    def _start_action(self) -> None:
        """Build the twin for the plan's next action (every draw from the env's generator)."""
        cfg = self.config
        action, intended = self._plan[self._k]
        seed = int(self.np_random.integers(2**31 - 1))
        rng_domain, rng_failure, rng_sensors = (np.random.default_rng([seed, k]) for k in (1, 2, 3))
        domain = sample_domain(cfg.domain, rng_domain) if cfg.randomise_domain else Domain()
        failure = sample_failure(action, intended, rng_failure)
        execution = Execution(action, seed, self.execution_config, domain=domain, failure=failure)
        camera_rng, mic_rng = rng_sensors.spawn(2)
        camera = HeadCamera(execution.world, execution.robot, self.camera_config, camera_rng, domain)
        microphone = None
        if cfg.sensors == "rgbda":
            audio = cfg.audio.with_domain(domain) if cfg.randomise_domain else cfg.audio
            materials = MaterialMap(execution.world, fallback=execution.scene.material_of).assign_robot(execution.robot)
            microphone = Microphone(execution.world, execution.robot, materials, audio, mic_rng)
        now = execution.world.time_s
        run = ActionRun(
            action,
            intended,
            failure,
            seed,
            domain,
            execution,
            camera,
            microphone,
            self._time_s,
            self._attempt_oracle(execution),
            now,
        )
        if self.reflex is not None:
            run.reflex = Reflex(execution, microphone, self.reflex, np.random.default_rng([seed, 4]))
        self.runs.append(run)
        self._begin_attempt(run)

    def _attempt_oracle(self, execution: Execution) -> OutcomeOracle:
        return OutcomeOracle(
            execution.action, execution.world, execution.scene, execution.robot, execution.oracle.config
        )

    def _begin_attempt(self, run: ActionRun) -> None:
        """Start watching an attempt: the monitor forgets, the camera takes a frame now."""
        run.attempt_start = run.execution.world.time_s
        run.camera.start_clock()
        run.last_frame_t = run.attempt_start
        if run.reflex is not None:
            run.reflex.rearm()
        if self.config.corrective:
            run.seen = see(run)
        if self.monitor is not None:  # the incremental verdict commits a frame every nominal duration / 8
            stream = self.monitor.stream
            stream.reset(stride_s=NOMINAL_DURATION_S[run.action] / stream.features.n_frames)
        self._probs = _no_verdict()
        self._take_frames(run, feed=True)

    def _advance(self, run: ActionRun, duration_s: float, feed: bool) -> None:
        """Run the execution for `duration_s` of simulated time (or until it ends, or the time limit); with
        `feed`, the monitor sees the frames and gives its verdict at the end."""
        world = run.execution.world
        end = world.time_s + min(duration_s, self.config.time_limit_s - self._time_s)
        while world.time_s < end - 1e-9:
            if not self._step_execution(run):
                break
            if run.reflex is not None and run.reflex.tick() is not None:
                run.execution.primitive.request_stop(backoff_m=run.reflex.config.backoff_m)
            run.attempt_oracle.observe()
            if world.steps % run.attempt_oracle.every == 0:
                self._note_contacts(run)
            self._tick_time(run)
            if run.camera.due():
                self._take_frames(run, feed)
        if feed:
            self._update_verdict(run)

    def _tick_time(self, run: ActionRun) -> None:
        self._time_s = run.start_s + run.execution.world.time_s - run.execution.start_s

    def _take_frames(self, run: ActionRun, feed: bool) -> None:
        """Capture the due frame; feed it, with the audio since the previous frame, to the monitor."""
        frame = run.camera.capture()
        run.frame = frame
        chunk = None
        if run.microphone is not None:
            chunk = run.microphone.read_chunk(run.last_frame_t, frame.t)
        self._interval_audio.append(chunk if chunk is not None else np.zeros(0, np.float32))
        if feed and self.monitor is not None:
            hand = None if frame.hand is None else (frame.hand.rgb, frame.hand.depth)
            self.monitor.stream.update(frame.rgb, frame.depth, chunk, frame.t - run.attempt_start, hand)
        run.last_frame_t = frame.t
        if self.config.record:
            self.recording.append((self._time_s, frame.rgb, self._probs.copy()))

    def _update_verdict(self, run: ActionRun) -> None:
        if self.monitor is None:
            return
        try:
            self._probs = self.monitor.probs(
                [label for label in possible_labels(run.action) if label != "success"],
                incremental=self.config.monitor_verdict == "incremental",
            )
        except ValueError:  # no visible frame yet (the arm in front of the camera): no verdict
            self._probs = _no_verdict()
        if run.first_alarm_s is None and 1.0 - self._probs[0] >= self.config.detect_threshold:
            run.first_alarm_s = self._time_s - run.start_s

    def _step_execution(self, run: ActionRun) -> bool:
        """One tick of `Execution.step`. Where the arm's planner finds no way (an IKError: a perceived target out
        of reach), the primitive is aborted into its safe retreat, as a robot's executive would; if the retreat
        finds none either, the arm stays where it is and the action ends."""
        try:
            return run.execution.step()
        except IKError as exc:
            self._planner_gave_up(run, exc)
            return True

    def _planner_gave_up(self, run: ActionRun, exc: IKError) -> None:
        primitive = run.execution.primitive
        run.planner_errors.append(str(exc))
        if primitive.stopped:
            primitive.done = True
        else:
            primitive.request_stop()

    def _run_primitive(self, run: ActionRun, primitive: Primitive) -> bool:
        """Step a primitive to its end outside `Execution.step` (a retreat, a put-back); False where its planner
        gave up (the primitive then counts as done where it stopped)."""
        try:
            while primitive.step():
                run.execution.oracle.observe()
                self._after_side_tick(run)
        except IKError as exc:
            run.planner_errors.append(str(exc))
            primitive.done = True
            return False
        return True

    def _retry(self, run: ActionRun, correction: np.ndarray | None = None) -> bool:
        """Stop, retreat, put a held object back, perceive again (or, with a `correction`, take the last plan
        corrected) and start the action over; False where the retreat or the put-back could not be planned (the
        action then ends as stopped)."""
        execution = run.execution
        primitive = execution.primitive
        if not primitive.done:
            primitive.request_stop()
            if not self._run_primitive(run, primitive):
                return False
        held = held_object(run)
        if held is not None:
            start_position = run.attempt_oracle.start[held][0]
            size = execution.scene.spec.object(held).size
            put_back = PutBack(
                run.action,
                execution.context,
                execution.targets,
                execution.world,
                held,
                size,
                start_position[:2],
                start_position[2] - size[2] / 2,
            )
            if not self._run_primitive(run, put_back) or held_object(run) is not None:
                return False
        if correction is not None:  # the plan follows the object where the failed attempt moved it
            followed = followed_by_camera(run)
            run.corrections[-1]["followed"] = np.round(followed[:2], 5).tolist()
            correction = correction + followed
        persists = not run.failure.nominal and self.np_random.random() < self.config.fault_persist_prob
        execution.retry(run.failure if persists else None, correction)  # drawn either way: episodes stay paired
        run.retries += 1
        run.attempt_oracle = self._attempt_oracle(execution)
        run.touched = {}
        self._begin_attempt(run)
        return True

    def _after_side_tick(self, run: ActionRun) -> None:
        """Bookkeeping of a physics tick stepped outside `Execution.step` (a retreat or a put-back)."""
        if run.reflex is not None:
            run.reflex.tick(react=False)
        self._tick_time(run)
        if run.camera.due():
            self._take_frames(run, feed=False)

    def _end_action(self, run: ActionRun, finished: bool) -> float:
        """Judge the action (`finished` False: cut off by the time limit, never a success); its reward share."""
        run.ended = True
        execution = run.execution
        outcome = execution.outcome()
        attempt = run.attempt_oracle.outcome(execution.true_targets, execution.primitive.phases)
        run.success = finished and attempt.label == "success"
        t0 = execution.start_s
        run.summary = {
            "action": run.action,
            "intended": run.intended,
            "cause": run.failure.cause,
            "seed": run.seed,
            "label": outcome.label,
            "success": bool(run.success),
            "finished": finished,
            "onset_s": None if outcome.onset_s is None else round(outcome.onset_s - t0, 4),
            "first_alarm_s": None if run.first_alarm_s is None else round(run.first_alarm_s, 4),
            "retries": run.retries,
            "stopped": run.stopped,
            "retry_refused": run.retry_refused,
            "planner_errors": list(run.planner_errors),
            "duration_s": round(execution.world.time_s - t0, 4),
            "damage": self._damage(run),
            "evidence": outcome.evidence,
        }
        if run.reflex is not None:
            run.summary["reflex"] = run.reflex.timed_events()
        if self.config.corrective:
            run.summary["corrections"] = run.corrections
        if run.microphone is not None:
            run.microphone.close()
        return self.config.success_reward / len(self._plan) if run.success else 0.0

    def _close_runs(self) -> None:
        for run in self.runs:
            run.execution.close()
        self.runs = []

    # --- observation and info ----------------------------------------------------------------------------------
    def _observation(self) -> dict:
        run = self.runs[-1]
        obs = {
            "probs": self._probs.copy(),
            "action_id": ACTIONS.index(run.action),
            "phase": PHASES.index(phase(run)),
            "progress": np.array([progress(run)], np.float32),
            "retries": run.retries,
            "can_retry": int(can_retry(run, self.config.max_retries)),
        }
        if run.reflex is not None:
            obs["reflex"] = int(run.reflex.triggered)
        if self.config.corrective:
            obs["seen_offset"] = np.clip(seen_offset(run), -1.0, 1.0).astype(np.float32)
        if self.config.obs_mode == "sensors":
            obs["rgb"] = run.frame.rgb.copy()
            obs["depth"] = run.frame.depth.astype(np.uint16, copy=True)
            if self.config.sensors == "rgbda":
                chunk = np.concatenate(self._interval_audio)[-self.audio_samples :] if self._interval_audio else []
                audio = np.zeros(self.audio_samples, np.float32)
                audio[self.audio_samples - len(chunk) :] = chunk
                obs["audio"] = np.clip(audio, -1.0, 1.0)
        self._interval_audio = []
        return obs

    def _info(self, over: bool = False) -> dict:
        """What happened so far (the oracle's, never shown to a policy as an observation): the label and onset of
        the current action once it ended ("pending" before), the damage so far; when the episode is `over`, also
        its success and one summary per action."""
        run = self.runs[-1]
        label, onset = (run.summary["label"], run.summary["onset_s"]) if run.ended else ("pending", None)
        info = {
            "action": run.action,
            "intended": run.intended,
            "cause": run.failure.cause,
            "label": label,
            "onset_s": None if onset is None else onset + run.start_s,  # None, not NaN: NaN != NaN breaks
            "first_alarm_s": None if run.first_alarm_s is None else run.first_alarm_s + run.start_s,  # equality
            "time_s": self._time_s,
            "retries": sum(r.retries for r in self.runs),
            "stopped": any(r.stopped for r in self.runs),
            "damage": self._episode_damage(),
        }
        if self.reflex is not None:
            info["reflex"] = [e for r in self.runs if r.reflex is not None for e in r.reflex.timed_events(r.start_s)]
        if self.config.corrective:
            info["corrections"] = [c for r in self.runs for c in r.corrections]
        if over:
            info["success"] = len(self.runs) == len(self._plan) and all(r.success for r in self.runs)
            info["episode"] = [r.summary for r in self.runs]
        return info

    # --- the scene's state -------------------------------------------------------------------------------------
    def _damage(self, run: ActionRun) -> dict:
        execution = run.execution
        return damage_terms(
            execution.outcome().evidence, len(execution.scene.particles), len(execution.oracle.first_touch)
        )

    def _episode_damage(self) -> dict:
        return total_damage(r.summary["damage"] if r.ended else self._damage(r) for r in self.runs)

    def _total_damage_cost(self) -> float:
        return self.config.damage_cost(self._episode_damage())

    def _third_person_view(self) -> np.ndarray:
        """(H, W, 3) uint8: the workspace seen from the front right, over the table."""
        world = self.runs[-1].execution.world
        w, h = self.config.render_size
        view = world.client.computeViewMatrix([1.75, -1.05, 1.45], [0.65, -0.2, 0.7], [0, 0, 1])
        projection = world.client.computeProjectionMatrixFOV(45.0, w / h, 0.05, 6.0)
        _, _, rgba, _, _ = world.client.getCameraImage(
            w, h, view, projection, renderer=pybullet.ER_TINY_RENDERER, flags=pybullet.ER_NO_SEGMENTATION_MASK
        )
        return np.asarray(rgba, np.uint8).reshape(h, w, 4)[..., :3].copy()


def _no_verdict() -> np.ndarray:
    """The probabilities before the monitor has said anything: all on success."""
    p = np.zeros(len(LABELS), np.float32)
    p[0] = 1.0
    return p


register_envs()
