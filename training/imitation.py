"""A warm start for the learner: a teacher's demonstrations, behaviour cloning, DAgger.

The FSM and the privileged ``lookahead`` search drive the suite better than a policy learns to
by reward alone in a million steps. A student that sees only the observation can still learn
their decisions: record what the teacher chose at every decision of training episodes
(:func:`record`), fit the policy to those choices by maximum likelihood under the action mask,
and its value head to the discounted returns of the demonstrations (:func:`clone`), then let
PPO fine-tune it on the reward. This is "learning by cheating" (Chen et al., 2019): a privileged
teacher that knows how the traffic will move, a student that drives from its sensors. DAgger
rounds (Ross et al., 2011) let the student drive and the teacher label the states the student
reaches, so the student learns to recover from its own mistakes.

A student copies the teacher's lane changes, and the states where they were safe, imperfectly:
where it changes and the teacher did not, the safety filter often refuses the change. So every
recorded decision also says which allowed behaviours the filter would have overridden there
(:class:`OverrideProbe`; the lookahead teacher drove each of them on its copy already), and the
fit can teach the student to avoid them (``refusal_weight``): it learns from its sensors where
the filter would say no, and needs the filter less.

A training config's ``imitation`` section (:data:`IMITATION_SCHEMA`) turns it on::

    imitation:
      teacher: lookahead        # fsm, mobil, idm or lookahead (privileged)
      episodes: 240             # teacher-driven training episodes of the mixture (or the env section)
      dagger_rounds: 2          # then rounds of episodes the student drives (teacher labels)
      demonstrations: null      # or a .npz of an earlier run (`demonstrations.npz`): added to (episodes: 0 to reuse it alone)
      refusal_weight: 10.0      # weight of the loss on behaviours the filter refused (0: not taught)

Episodes are the training envs' own (a mixture's, seeded from :data:`DEMONSTRATION_SEEDS`, apart
from every evaluation's); the demonstrations are saved to the run folder as
``demonstrations.npz`` and the cloned policy as ``warm_start.zip`` before PPO starts.
"""

from __future__ import annotations

import copy
import inspect
import math
import multiprocessing as mp
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from tqdm import tqdm

import agents
from agents.ppo import saved_algorithm
from envs.config import ConfigError, Spec, choice, env_config, free, integer, number, resolve, text
from envs.env import HighwayLoopEnv
from envs.mixture import ScenarioMixtureEnv
from training.periodic_evaluation import start_evaluation_process
from training.processes import limit_threads, subprocess_start_method

TEACHERS = ("fsm", "mobil", "idm", "lookahead")
KEEP = 0
"""Behaviour.ACC: keep the lane (the teacher's choice at 97 % of decisions)."""
DEMONSTRATION_SEEDS = 5_000_000
"""Episode k of round r is reset with seed ``DEMONSTRATION_SEEDS + 100_000 * r + training.seed * 10_000 + k``
(a mixture then draws its scenario and its own episode seed from it): far from every evaluation seed."""

IMITATION_DEFAULTS: dict[str, Any] = {
    "teacher": "lookahead", "teacher_config": None, "episodes": 120, "demonstrations": None,
    "dagger_rounds": 0, "dagger_episodes": 60, "dagger_beta": 0.5, "dagger_beta_decay": 1.0, "jobs": 2,
    "epochs": 30, "batch_size": 256, "learning_rate": 1.0e-3, "value_coef": 0.5, "validation_share": 0.1,
    "change_weight": 1.0, "refusal_weight": 0.0, "anchor_steps": 0, "final_fit": "continue",
}


def _existing_file(value: str, cfg: Mapping[str, Any]) -> str | None:
    return None if Path(value).is_file() else f"no file {value!r} (a demonstrations.npz of an earlier run)"


IMITATION_SCHEMA: dict[str, Spec] = {
    "teacher": choice(*TEACHERS),
    "teacher_config": free(),
    "episodes": integer(ge=0, why="teacher-driven episodes to record (0: only `demonstrations`)"),
    "demonstrations": text(null=True, check=_existing_file),  # added to: `episodes` and the DAgger rounds record on top
    "dagger_rounds": integer(ge=0),
    "dagger_episodes": integer(ge=1, why="student-driven episodes per DAgger round"),
    "dagger_beta": number(ge=0, le=1, why="chance that the teacher's choice is driven at a decision of DAgger round 1"),
    "dagger_beta_decay": number(ge=0, le=1, why="the chance of round r is dagger_beta * dagger_beta_decay ** (r - 1)"),
    "jobs": integer(ge=1, why="processes recording episodes"),
    "epochs": integer(ge=1),
    "batch_size": integer(ge=2),
    "learning_rate": number(gt=0, from_text=True),
    "value_coef": number(ge=0, why="weight of the value head's loss (0: the value head is left untrained)"),
    "validation_share": number(ge=0, lt=1, why="share of the episodes held out to measure agreement"),
    "change_weight": number(gt=0, why="weight of a decision where the teacher leaves ACC (lane changes are rare: 3 % "
                                      "of the lookahead's decisions, and the ones that matter)"),
    "refusal_weight": number(ge=0, why="weight of -log P(a behaviour the safety filter lets through), taught "
                                       "from what the filter refused at each recorded decision (0: not taught)"),
    "final_fit": choice("continue", "fresh"),   # the fit after the last DAgger round: from the weights before, or new ones
    "anchor_steps": integer(ge=0, why="cloning minibatches on the demonstrations after every PPO update of the "
                                      "fine-tuning (training.anchor; 0: none)"),
}
"""Every key of a training config's ``imitation`` section (:data:`IMITATION_DEFAULTS`)."""


def resolve_imitation(section: Mapping[str, Any] | None) -> dict | None:
    """The checked ``imitation`` section over :data:`IMITATION_DEFAULTS` (None: no warm start)."""
    if section is None:
        return None
    cfg = resolve(IMITATION_DEFAULTS, section, IMITATION_SCHEMA, where="imitation")
    if cfg["episodes"] == 0 and cfg["demonstrations"] is None:
        raise ConfigError("imitation.episodes: 0 records nothing; give imitation.demonstrations (a .npz) or episodes >= 1")
    return cfg


# --- demonstrations -------------------------------------------------------------------------------

@dataclass
class Demonstrations:
    """The teacher's decisions, one row per decision: what the student saw, which behaviours
    were allowed, what the teacher chose, the reward of the step driven, and its episode."""

    obs: np.ndarray          # (n, obs_dim) float32
    masks: np.ndarray        # (n, actions) bool
    actions: np.ndarray      # (n,) int64, the teacher's choice
    rewards: np.ndarray      # (n,) float64, of the step driven (the teacher's or the student's choice)
    episode: np.ndarray      # (n,) int32, row -> episode index
    terminated: np.ndarray   # (episodes,) bool: ended by a collision or leaving the road (no bootstrap)
    scenarios: list[str] = field(default_factory=list)   # per episode
    driven_by_teacher: np.ndarray | None = None           # (n,) bool
    refused: np.ndarray | None = None                     # (n, actions) bool: allowed behaviours the safety
    #                                                       filter would have overridden there (None: not known)

    def __post_init__(self) -> None:
        if self.driven_by_teacher is None:
            self.driven_by_teacher = np.ones(len(self.actions), bool)
        if self.refused is None:   # files of before the labels: nothing known to be refused
            self.refused = np.zeros(self.masks.shape, bool)

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def episodes(self) -> int:
        return len(self.terminated)

    def save(self, path: str | os.PathLike) -> None:
        np.savez_compressed(path, obs=self.obs, masks=self.masks, actions=self.actions, rewards=self.rewards,
                            episode=self.episode, terminated=self.terminated, scenarios=np.array(self.scenarios),
                            driven_by_teacher=self.driven_by_teacher, refused=self.refused)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Demonstrations":
        try:
            with np.load(path, allow_pickle=False) as data:
                return cls(obs=data["obs"], masks=data["masks"].astype(bool), actions=data["actions"].astype(np.int64),
                           rewards=data["rewards"], episode=data["episode"].astype(np.int32),
                           terminated=data["terminated"].astype(bool), scenarios=[str(s) for s in data["scenarios"]],
                           driven_by_teacher=data["driven_by_teacher"].astype(bool),
                           refused=data["refused"].astype(bool) if "refused" in data.files else None)
        except (OSError, KeyError, ValueError) as err:
            raise ConfigError(f"imitation.demonstrations: {str(path)!r} is not a demonstrations file ({err})") from None

    @classmethod
    def concatenate(cls, parts: Sequence["Demonstrations"]) -> "Demonstrations":
        offsets = np.cumsum([0] + [p.episodes for p in parts[:-1]])
        return cls(obs=np.concatenate([p.obs for p in parts]), masks=np.concatenate([p.masks for p in parts]),
                   actions=np.concatenate([p.actions for p in parts]),
                   rewards=np.concatenate([p.rewards for p in parts]),
                   episode=np.concatenate([p.episode + o for p, o in zip(parts, offsets, strict=True)]).astype(np.int32),
                   terminated=np.concatenate([p.terminated for p in parts]),
                   scenarios=[s for p in parts for s in p.scenarios],
                   driven_by_teacher=np.concatenate([p.driven_by_teacher for p in parts]),
                   refused=np.concatenate([p.refused for p in parts]))

    def returns(self, gamma: float) -> np.ndarray:
        """Discounted returns-to-go of every row. An episode the time limit cut short is
        bootstrapped with its mean reward held for ever (r̄ / (1 − γ)), not with 0: the drive
        would have gone on."""
        out = np.empty(len(self))
        for e in range(self.episodes):
            rows = np.flatnonzero(self.episode == e)
            r = self.rewards[rows]
            tail = 0.0 if self.terminated[e] or not len(r) else float(r.mean()) / (1.0 - gamma) if gamma < 1 else 0.0
            g = tail
            for k in range(len(r) - 1, -1, -1):   # one pass per episode: a few hundred rows
                g = r[k] + gamma * g
                out[rows[k]] = g
        return out


# --- recording (one process per job; each builds its env and drivers once) ----------------------

_WORKER: dict[str, Any] = {}


def _teacher(name: str, config: Mapping[str, Any] | None):
    return agents.make(name, config=dict(config)) if config else agents.make(name)


def _worker_env(mixture: Mapping[str, Any] | None, overrides: Mapping[str, Any]):
    key = repr((mixture, overrides))
    if _WORKER.get("env_key") != key:
        if mixture is not None:
            env = ScenarioMixtureEnv(mixture, overrides)
        else:
            env = HighwayLoopEnv(config=env_config(dict(overrides)))
        _WORKER.update(env=env, env_key=key)
    return _WORKER["env"]


def _student(path: str | None):
    if path is None:
        return None
    if _WORKER.get("student_path") != path:
        _WORKER.update(student=agents.make(saved_algorithm(path), path=path, deterministic=True), student_path=path)
    return _WORKER["student"]


class OverrideProbe:
    """Which allowed behaviours the safety filter would override if one were requested now: each is
    driven for one decision period on a copy of the env, restored from its snapshot (the traffic is
    deterministic given it, so the copy's period is the one the env would drive). The lookahead
    teacher has driven those periods in its search already (``first_periods``): they are read off it."""

    def __init__(self) -> None:
        self._copies: dict[int, Any] = {}   # id of the env copied -> its copy (a mixture has one env a variant)

    def __call__(self, env, teacher, mask: np.ndarray) -> np.ndarray:
        allowed = [int(b) for b in np.flatnonzero(mask)]
        periods = getattr(teacher, "first_periods", {})
        if all(b in periods for b in allowed):
            return np.array([b in periods and bool(periods[b]["overridden"]) for b in range(len(mask))])

        inner = getattr(env, "env", env).unwrapped   # a mixture's variant of this episode
        twin = self._copies.get(id(inner))
        if twin is None or twin.config != inner.config:
            twin = self._copies[id(inner)] = HighwayLoopEnv(copy.deepcopy(inner.config))
        state, refused = inner.get_state(), np.zeros(len(mask), bool)
        for b in allowed:
            twin.set_state(state)
            twin.world.recording = False   # a trace changes nothing and costs a third more
            refused[b] = bool(twin.step(b)[4]["overridden"])
        return refused


def record_episode(job: Mapping[str, Any]) -> dict:
    """One episode: the teacher chooses at every decision; the student's choice (when there is a
    student) is driven instead with probability ``1 − beta``. Returns the rows as arrays."""
    limit_threads()
    env = _worker_env(job["mixture"], job["overrides"])
    teacher = _teacher(job["teacher"], job["teacher_config"])
    student = _student(job["student"])
    rng = np.random.default_rng(job["seed"])
    obs, info = env.reset(seed=job["seed"])
    inner = getattr(env, "env", env)
    if hasattr(teacher, "bind"):
        teacher.bind(inner)
    teacher.reset(job["seed"])
    if student is not None:
        student.reset(job["seed"])
    probe = _WORKER.setdefault("probe", OverrideProbe())
    rows: dict[str, list] = {"obs": [], "masks": [], "actions": [], "rewards": [], "teacher": [], "refused": []}
    terminated = truncated = False
    while not (terminated or truncated):
        mask = np.asarray(info["action_mask"], bool)
        choice_ = int(teacher.act(obs, info))
        rows["refused"].append(probe(env, teacher, mask))
        driven, by_teacher = choice_, True
        if student is not None and rng.random() >= job["beta"]:
            driven, by_teacher = int(student.act(obs, info)), False
        rows["obs"].append(obs)
        rows["masks"].append(mask)
        rows["actions"].append(choice_)
        rows["teacher"].append(by_teacher)
        obs, reward, terminated, truncated, info = env.step(driven)
        rows["rewards"].append(float(reward))
    return {"obs": np.asarray(rows["obs"], np.float32), "masks": np.asarray(rows["masks"], bool),
            "actions": np.asarray(rows["actions"], np.int64), "rewards": np.asarray(rows["rewards"]),
            "teacher": np.asarray(rows["teacher"], bool), "refused": np.asarray(rows["refused"], bool),
            "terminated": bool(terminated),
            "scenario": str(info.get("scenario", job["overrides"].get("traffic", "env")))}


def record(teacher: str, *, mixture: Mapping[str, Any] | None, overrides: Mapping[str, Any], episodes: int,
           first_seed: int, teacher_config: Mapping[str, Any] | None = None, student: str | None = None,
           beta: float = 1.0, jobs: int = 1, progress: bool = False, desc: str = "demonstrations") -> Demonstrations:
    """``episodes`` episodes driven by ``teacher`` (or, with ``student``, a model file, by the
    student w.p. ``1 − beta`` at each decision), seeds ``first_seed + k``; ``jobs`` processes."""
    job_list = [{"teacher": teacher, "teacher_config": teacher_config, "mixture": mixture, "overrides": dict(overrides),
                 "student": student, "beta": beta, "seed": first_seed + k} for k in range(episodes)]
    bar = tqdm(total=episodes, unit="episode", desc=desc, disable=not progress, dynamic_ncols=True)
    results: list[dict] = []
    try:
        if jobs == 1:
            for job in job_list:
                results.append(record_episode(job))
                bar.update()
        else:
            with ProcessPoolExecutor(jobs, mp_context=mp.get_context(subprocess_start_method()),
                                     initializer=start_evaluation_process, initargs=(os.getpid(),)) as pool:
                for res in pool.map(record_episode, job_list):   # in seed order: the same file every time
                    results.append(res)
                    bar.update()
    finally:
        bar.close()
    return _demonstrations(results)


def _demonstrations(results: Sequence[dict]) -> Demonstrations:
    return Demonstrations(
        obs=np.concatenate([r["obs"] for r in results]), masks=np.concatenate([r["masks"] for r in results]),
        actions=np.concatenate([r["actions"] for r in results]), rewards=np.concatenate([r["rewards"] for r in results]),
        episode=np.concatenate([np.full(len(r["actions"]), e, np.int32) for e, r in enumerate(results)]),
        terminated=np.array([r["terminated"] for r in results], bool), scenarios=[r["scenario"] for r in results],
        driven_by_teacher=np.concatenate([r["teacher"] for r in results]),
        refused=np.concatenate([r["refused"] for r in results]))


# --- cloning ---------------------------------------------------------------------------------------

def clone(model, demos: Demonstrations, *, epochs: int, batch_size: int, learning_rate: float, gamma: float,
          value_coef: float = 0.5, validation_share: float = 0.1, change_weight: float = 1.0,
          refusal_weight: float = 0.0, seed: int = 0, progress: bool = False) -> list[dict]:
    """Fit ``model``'s policy to the teacher's choices (cross-entropy under the action mask) and
    its value head to the demonstrations' discounted returns; whole episodes are held out
    (``validation_share``) to measure how often the student agrees with the teacher. With
    ``refusal_weight``, the policy is also taught what the filter refuses: ``−log π(not refused | s)``,
    the probability of every behaviour the filter would have let through there (``demos.refused``;
    the teacher's choice counts as one, and so, for a policy without masks, does no behaviour the
    mask forbids). Returns one line per epoch (loss, agreement on the training and held-out rows)."""
    import torch

    policy = model.policy
    masked = takes_masks(policy)
    rng = np.random.default_rng(seed)
    order = rng.permutation(demos.episodes)
    held = set(order[: int(round(validation_share * demos.episodes))].tolist())
    is_held = np.isin(demos.episode, list(held))
    train_rows, held_rows = np.flatnonzero(~is_held), np.flatnonzero(is_held)
    if not len(train_rows):
        raise ConfigError(f"imitation: {demos.episodes} episodes leave none to learn from at validation_share "
                          f"{validation_share:g}; record more episodes or lower it")
    obs = torch.as_tensor(demos.obs)
    masks = torch.as_tensor(demos.masks)
    actions = torch.as_tensor(demos.actions)
    refused, weights = refusals_and_weights(demos, change_weight)
    returns = torch.as_tensor(demos.returns(gamma), dtype=torch.float32)
    # the value loss in units of the returns' size, so that it weighs about as much as the policy's
    scale = float(returns[train_rows].square().mean().sqrt().clamp(min=1e-6))
    optimiser = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    history = []
    bar = tqdm(range(epochs), unit="epoch", desc="behaviour cloning", disable=not progress, dynamic_ncols=True)
    for epoch in bar:
        policy.set_training_mode(True)
        perm = rng.permutation(train_rows)
        total, n = 0.0, 0
        for start in range(0, len(perm), batch_size):
            rows = torch.as_tensor(perm[start:start + batch_size])
            log_probs, values = policy_forward(policy, masked, obs[rows], masks[rows])
            loss = (choice_loss(log_probs, actions[rows], weights[rows])
                    + value_coef * (((values.flatten() - returns[rows]) / scale) ** 2).mean())
            if refusal_weight:
                loss = loss - refusal_weight * let_through(log_probs, refused[rows])
            optimiser.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimiser.step()
            total += loss.item() * len(rows)
            n += len(rows)
        line = {"epoch": epoch + 1, "loss": total / n,
                **agreement(policy, masked, obs[train_rows], actions[train_rows], masks[train_rows], refused[train_rows]),
                **agreement(policy, masked, obs[held_rows], actions[held_rows], masks[held_rows], refused[held_rows],
                            "held_out_")}
        history.append(line)
        bar.set_postfix_str(f"agree {line['agreement']:.3f}, changes {line['change_recall']:.3f}", refresh=False)
    policy.set_training_mode(False)
    return history


def refusals_and_weights(demos: Demonstrations, change_weight: float):
    """Per row, the behaviours the filter refuses (what the mask forbids too; never the teacher's
    choice) and the weight of the teacher's choice (``change_weight`` where it left ACC), as tensors."""
    import torch

    actions = torch.as_tensor(demos.actions)
    refused = torch.as_tensor(demos.refused | ~demos.masks)   # the filter overrides what the mask forbids too
    refused[torch.arange(len(actions)), actions] = False
    return refused, torch.where(actions != KEEP, change_weight, 1.0).float()


def choice_loss(log_probs, actions, weights):
    """The weighted cross-entropy of the teacher's choices on a batch of rows."""
    log_prob = log_probs.gather(1, actions[:, None]).squeeze(1)
    return -(weights * log_prob).sum() / weights.sum()


def let_through(log_probs, refused):
    """The mean over a batch of rows of log π(a behaviour the filter lets through | s): the
    refusal term, taught with weight ``refusal_weight``."""
    return log_probs.masked_fill(refused, -math.inf).logsumexp(dim=1).mean()


def takes_masks(policy) -> bool:
    """Whether the policy takes action masks (MaskablePPO's) in its distribution."""
    return "action_masks" in inspect.signature(policy.evaluate_actions).parameters


def policy_forward(policy, masked: bool, obs, masks):
    """The policy's log-probabilities of every behaviour (under the mask, for a masked policy) and
    its values, in one pass of each network."""
    import torch

    dist = policy.get_distribution(obs, action_masks=masks) if masked else policy.get_distribution(obs)
    return torch.log_softmax(dist.distribution.logits, dim=1), policy.predict_values(obs)


def agreement(policy, masked: bool, obs, actions, masks, refused=None, prefix: str = "") -> dict:
    """How the policy's most likely allowed behaviour compares with the teacher's choice:
    ``agreement`` over the rows where there was a choice (more than one behaviour allowed),
    ``change_recall`` over the rows where the teacher left ACC (it did the same), and
    ``false_changes`` over the rows where the teacher kept ACC (it did not); with ``refused`` (rows
    × behaviours), ``refused_choices``, the share of the rows with a choice where it would choose
    one the filter refuses."""
    import torch

    if not len(actions):
        return {}
    with torch.no_grad():
        dist = policy.get_distribution(obs, action_masks=masks) if masked else policy.get_distribution(obs)
        logits = dist.distribution.logits
        if not masked:   # an unmasked policy is judged on what it may do too: the filter would refuse the rest
            logits = logits.masked_fill(~masks, -math.inf)
        chosen = logits.argmax(dim=1)
        same = chosen == actions
    choice_rows, changes = masks.sum(dim=1) > 1, actions != KEEP
    share = lambda hit, rows: float(hit[rows].float().mean()) if bool(rows.any()) else math.nan  # noqa: E731
    out = {f"{prefix}agreement": share(same, choice_rows), f"{prefix}change_recall": share(same, changes),
           f"{prefix}false_changes": share(~same, choice_rows & ~changes)}
    if refused is not None:
        out[f"{prefix}refused_choices"] = share(refused.gather(1, chosen[:, None]).squeeze(1), choice_rows)
    return out


# --- the warm start of a training run -------------------------------------------------------------

def warm_start(model, cfg: Mapping[str, Any], out: Path, progress: bool = False) -> dict:
    """Record (or load) the demonstrations of ``cfg["imitation"]``, run its DAgger rounds and
    clone the teacher into ``model``; saves ``demonstrations.npz`` and ``warm_start.zip`` in
    ``out``. Returns the imitation metrics for ``metrics.json``."""
    im, t = cfg["imitation"], cfg["training"]   # checked by training.run_config.resolve_config (dqn refused there)
    gamma = float(cfg["hyperparameters"].get("gamma", model.gamma))
    started = time.perf_counter()
    parts = [Demonstrations.load(im["demonstrations"])] if im["demonstrations"] else []
    for demos in parts:
        _check_fits(demos, model, im["demonstrations"])
    kw = dict(mixture=cfg.get("mixture"), overrides=cfg["env"], teacher_config=im["teacher_config"], jobs=im["jobs"],
              progress=progress)
    base_seed = DEMONSTRATION_SEEDS + t["seed"] * 10_000
    if im["episodes"]:
        parts.append(record(im["teacher"], episodes=im["episodes"], first_seed=base_seed,
                            desc=f"{im['teacher']} drives", **kw))
    initial = copy.deepcopy(model.policy.state_dict())
    fits = [_fit(model, Demonstrations.concatenate(parts), im, gamma, t["seed"], progress)]
    for r in range(1, im["dagger_rounds"] + 1):
        with tempfile.TemporaryDirectory(prefix="highway-loop-dagger-") as folder:
            student = os.path.join(folder, "student.zip")
            model.save(student)
            parts.append(record(im["teacher"], episodes=im["dagger_episodes"], first_seed=base_seed + 100_000 * r,
                                student=student, beta=im["dagger_beta"] * im["dagger_beta_decay"] ** (r - 1),
                                desc=f"DAgger round {r}", **kw))
        if r == im["dagger_rounds"] and im["final_fit"] == "fresh":
            # the last fit only makes the policy that PPO starts from: fitted once on the whole
            # recording from the initial weights, not on top of three fits to parts of it
            model.policy.load_state_dict(initial)
        fits.append(_fit(model, Demonstrations.concatenate(parts), im, gamma, t["seed"], progress))
    demos = Demonstrations.concatenate(parts)
    demos.save(out / "demonstrations.npz")
    model.save(out / "warm_start.zip")
    return {"teacher": im["teacher"], "decisions": len(demos), "episodes": demos.episodes,
            "seconds": time.perf_counter() - started, "fits": fits,
            "teacher_action_share": np.bincount(demos.actions, minlength=demos.masks.shape[1]).tolist()}


def _check_fits(demos: Demonstrations, model, path: str) -> None:
    """A recording of another observation or action set would fail deep in torch: name it here."""
    obs_dim, actions = int(np.prod(model.observation_space.shape)), int(model.action_space.n)
    if demos.obs.shape[1] != obs_dim or demos.masks.shape[1] != actions:
        raise ConfigError(
            f"imitation.demonstrations: {str(path)!r} holds observations of {demos.obs.shape[1]} entries and "
            f"{demos.masks.shape[1]} actions, this run's env has {obs_dim} and {actions}: give the env the "
            f"observation keys of the run that recorded it (its config.yaml), or record anew (episodes >= 1)")


def _fit(model, demos: Demonstrations, im: Mapping[str, Any], gamma: float, seed: int, progress: bool) -> dict:
    history = clone(model, demos, epochs=im["epochs"], batch_size=im["batch_size"], learning_rate=im["learning_rate"],
                    gamma=gamma, value_coef=im["value_coef"], validation_share=im["validation_share"],
                    change_weight=im["change_weight"], refusal_weight=im["refusal_weight"], seed=seed,
                    progress=progress)
    return {"decisions": len(demos), "episodes": demos.episodes, **history[-1]}
