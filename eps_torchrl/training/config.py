"""The typed recipe config (hydra schema) and its start-up checks.

Every recipe composes ``configs/<method>.yaml`` on top of :class:`RecipeConfig`, so hydra
rejects unknown keys and ill-typed values before anything runs; :func:`validate` checks the
ranges hydra cannot (one line naming the value and what is allowed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any

import torch
from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from eps_torchrl.envs.domain import WORLDS, Domain, load_domain
from eps_torchrl.envs.layout import LayoutError
from eps_torchrl.evaluation.rollouts import finished_return, run_folder
from eps_torchrl.humans.synthetic import LabelerSettings
from eps_torchrl.training.loggers import BACKENDS, WANDB_MODES
from eps_torchrl.transforms.lambda_schedule import LambdaSchedule, check_hold
from eps_torchrl.transforms.reshaped_reward import BOUNDS, SPREADS, STEPS
from eps_torchrl.utils.cpu import BF16_MODES


class ConfigError(ValueError):
    """A config value is out of range; the message names the key, the value and what is allowed."""


@dataclass
class LoggerConfig:
    backend: str = "wandb"  # wandb | csv | none
    mode: str = "offline"  # W&B only: offline | online | disabled
    project: str = "eps_torchrl"  # the W&B project
    group: Any = None  # W&B group (the comparison a run belongs to); null: the domain's name
    tags: list = field(default_factory=list)  # W&B tags beside the automatic human/oracle/world ones


@dataclass
class CollectConfig:
    num_envs: int = 8  # batched envs stepped together by the collector
    frames_per_batch: int = 200  # frames per collected batch (a multiple of collect.num_envs)
    init_random_frames: int = 2000  # uniform random actions, and no updates, before this
    # Probability that a training episode starts anywhere on the free floor (exploring
    # starts). The progress reward is potential-based, so it gives no lasting pull to the
    # goal: without this, SAC rarely ever finds the goal (see README). Eval uses the start.
    exploring_starts: float = 0.5


@dataclass
class SACConfig:
    gamma: float = 0.99  # discount
    tau: float = 0.005  # Polyak rate of the target critics
    lr: float = 3e-4  # Adam learning rate of actor, critics and alpha
    hidden: list[int] = field(default_factory=lambda: [256, 256])  # hidden widths of actor and critics
    alpha_init: float = 1.0  # initial entropy temperature (learned)
    target_entropy: Any = "auto"  # "auto" = -|A| (discrete actions: target_entropy_weight * log n)
    target_entropy_weight: float = 0.3  # discrete actions only; TorchRL's 0.98 keeps the policy near uniform
    batch_size: int = 256  # transitions per SAC update
    buffer_size: int = 100_000  # replay buffer capacity (transitions)
    updates_per_frame: float = 1.0  # SAC updates per collected frame
    compile: Any = None  # a torch.compile backend for the update: aot_eager | inductor
    # auto (stacked for continuous actions, torchrl for the driving domain's discrete ones, or
    # with compile) | torchrl (TorchRL's SACLoss) | stacked (the same losses as one batched step)
    updater: str = "auto"
    # the stacked step's forward in bfloat16 autocast: off | on | auto (on where the CPU has
    # bf16 instructions, eps_torchrl.utils.cpu); weights and Adam stay fp32
    bf16: str = "off"


@dataclass
class EvalConfig:
    episodes: int = 100  # deterministic episodes, run as one batched env
    every: int = 5000  # frames between evaluations (the learning curve)
    seed: int = 12345  # seed of the evaluation envs: every evaluation sees the same starts


@dataclass
class RecipeConfig:
    method: str = "sac"  # the method the run reports (each recipe's yaml sets it; picks the schema)
    domain: Any = MISSING  # a layout (configs/domain/*.yaml)
    # agent: the true dynamics; human: train in the domain's default human's believed world
    # (T_H as the dynamics: the human-expected policy); evaluation is always in the real world.
    world: str = "agent"
    seed: int = 0  # seeds torch, numpy, random and the envs: a run is reproducible from it
    frames: int = 30_000  # the budget: env steps collected (a multiple of collect.frames_per_batch)
    device: str = "cpu"  # torch device of the networks and the navigation envs
    # torch intra-op threads; 0: one per core this process may use. Processes that share the
    # machine pass 1 each (the reproduction grid's tasks do), or they oversubscribe its cores.
    threads: int = 0
    # glibc: keep freed tensor memory in the heap (no page faults per update; eps_torchrl.utils.heap)
    keep_freed_memory: bool = True
    run_dir: str = MISSING  # where the run writes eval.json, figures, checkpoints and logs
    resume: Any = None  # path to a checkpoint (e.g. RUN/checkpoints/last.pt)
    # a run into a run_dir that holds a run replaces it (else it is refused), unless it resumes
    # that folder's own checkpoint
    overwrite: bool = False
    checkpoint_every: int = 5000  # frames between checkpoints (checkpoints/last.pt, written atomically)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    collect: CollectConfig = field(default_factory=CollectConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


SELECTORS = ("uniform", "entropy", "disagreement")


@dataclass
class PreferenceConfig:
    """Steps 2-4 of Algorithm 1 (``eps_torchrl.preferences.PreferenceLearner``)."""

    segment_length: int = 10  # steps per segment of a query pair
    queries: int = 1500  # pairs sent to the labeler in all (her budget)
    pairs_per_query: int = 150  # pairs per query round
    candidates: int = 500  # candidate pairs the selector chooses from each round
    query_every: int = 2000  # frames between query rounds
    start_after: int = 2000  # frames before the first round and the first T^_A fit
    dynamics_steps: int = 20  # T^_A gradient steps per collected batch
    reward_epochs: int = 20  # u^_H epochs over all answers after each round
    reward_lr: float = 1e-3  # AdamW learning rate of the u^_H fit
    normalizer_samples: int = 4096  # raw buffer transitions the normaliser is refitted on
    normalizer: str = "shift"  # shift (u's mean to r_A's, scale kept) | affine (spread too) | center (mean 0)
    normalizer_steps: str = "nonterminal"  # statistics over nonterminal transitions | all
    model: str = "expectation"  # expectation (EPS) | bradley_terry (DRLHP)
    members: int = 1  # reward ensemble size
    selector: str = "entropy"  # uniform | entropy | disagreement
    recent_frames: int = 0  # > 0: query segments from the last this many frames (0: whole buffer)
    pessimism: float = 0.0  # reshape with mean - pessimism * std over the reward ensemble
    # auto (task_reward where R_H = r_A is known, see resolved_bound) | none | task_reward
    # (u_norm <= r_A, as u_H = R_H - KL when R_H = r_A)
    bound: str = "auto"
    bound_steps: str = "nonterminal"  # the bound caps nonterminal transitions | all
    # the u^_H and T^_A fits' hidden layers in bfloat16 autocast: off | on | auto (on where the CPU has
    # bf16 instructions); output layers, losses, weights and optimisers stay fp32
    # (benchmarks/bf16_fit_error.py)
    bf16: str = "off"


BOUND_CHOICES = ("auto", *BOUNDS)
SYNTHETIC_HUMANS = ("default", "unbiased")


def domain_of(cfg: DictConfig) -> Domain:
    """The config's domain (``domain.kind: driving`` or a navigation layout); a ConfigError if bad."""
    spec = OmegaConf.to_container(cfg.domain, resolve=True)
    try:
        domain = load_domain(spec)
        domain.check_available()  # what the domain's envs need installed
    except LayoutError:
        raise
    except (ValueError, ImportError) as err:
        raise ConfigError(str(err)) from err
    return domain


def _check_lam_budget(cfg: DictConfig) -> None:
    """``lam_schedule=auto`` needs a budget in (0, 1), the task reward in ``r~`` and a SAC run
    whose return is the reference; a budget is refused with any other schedule."""
    if cfg.lam_schedule != "auto":
        if cfg.lam_budget != 0:
            raise ConfigError(f"lam_budget={cfg.lam_budget} does nothing with lam_schedule={cfg.lam_schedule}; "
                              "allowed: lam_schedule=auto, or lam_budget=0")
        return
    try:
        check_hold(cfg.lam_hold_evals, cfg.lam_hold_success)
    except ValueError as err:
        raise ConfigError(str(err)) from err
    if not 0 < cfg.lam_budget < 1:
        raise ConfigError(f"lam_budget={cfg.lam_budget} is not allowed with lam_schedule=auto; allowed: the "
                          "share of SAC's return given up for explicability, in (0, 1), e.g. lam_budget=0.03")
    if cfg.task_weight == 0:
        raise ConfigError("lam_schedule=auto is not allowed with task_weight=0 (DRLHP): it holds the task "
                          "return to a budget, and r~ has no task reward; allowed: task_weight > 0")
    if not cfg.compare.sac_run:
        raise ConfigError("lam_schedule=auto needs compare.sac_run=<a finished SAC run folder, same domain and "
                          "seed>: its evaluation return is the reference the budget is a share of")
    reference = finished_return(cfg.compare.sac_run)
    if reference is None:
        raise ConfigError(f"compare.sac_run={cfg.compare.sac_run!r} holds no eval.json; allowed for "
                          "lam_schedule=auto: a finished SAC run folder")
    if not reference > 0:
        raise ConfigError(f"compare.sac_run={cfg.compare.sac_run!r} has return {reference:.2f}; allowed for "
                          "lam_schedule=auto: a SAC run whose return is > 0 (a share of it is the budget)")


def resolved_bound(cfg: DictConfig, domain: Domain | None = None) -> str:
    """The ``preferences.bound`` a run uses. ``"auto"`` is ``"task_reward"`` where ``R_H = r_A`` is
    known: learned EPS (``r_A`` in its reward) labelled by a synthetic human of a domain whose
    humans share the task's reward (the navigation grids; the appendix's footnote 1). Elsewhere it
    is ``"none"``: DRLHP, the driving raters (their own ``R_H``), people labelling (``R_H``
    unknown), and the oracle (its exact ``u_H`` needs no guard against a fit's errors)."""
    bound = cfg.preferences.bound
    if bound != "auto":
        return bound
    domain = domain or domain_of(cfg)
    learned_eps = cfg.task_weight > 0 and not cfg.get("oracle", False)
    synthetic = cfg.get("human", {}).get("kind", "default") in SYNTHETIC_HUMANS
    return "task_reward" if domain.human_reward_is_task_reward and learned_eps and synthetic else "none"


SAC_UPDATERS = ("auto", "torchrl", "stacked")


def resolved_updater(cfg: DictConfig, domain: Domain | None = None) -> str:
    """The ``sac.updater`` a run uses. ``"auto"`` is ``"stacked"`` (TorchRL SACLoss's losses as one
    batched step with fused Adam, ``eps_torchrl.training.FusedSACUpdater``) for continuous
    actions, and ``"torchrl"`` for discrete ones (``DiscreteSACLoss`` does not stack) or with
    ``sac.compile`` (which compiles TorchRL's loss)."""
    update = cfg.sac.updater
    if update != "auto":
        return update
    domain = domain or domain_of(cfg)
    return "torchrl" if domain.discrete_actions or cfg.sac.compile else "stacked"


HUMAN_KINDS = ("default", "unbiased", "web", "web_async")


@dataclass
class WebConfig:
    """The labelling service of ``human=web`` / ``human=web_async`` (docs/labelling.md)."""

    host: str = "127.0.0.1"  # this machine only; 0.0.0.0 to let others on the network label
    port: int = 8765  # 0: any free port (the URL is printed and saved in <run_dir>/labelling.json)
    token: Any = None  # the session token in the URL (default: a fresh random one)
    timeout_s: float = 600.0  # web: the longest wait for one round's answers
    db: Any = None  # the label database (default: <run_dir>/labels.sqlite)
    answers_per_pair: int = 1  # people asked about each pair


@dataclass
class HumanConfig:
    """Who answers (configs/human/*.yaml): a synthetic human (her belief is the domain's) or people."""

    # default (the domain's biased human) | unbiased (T_H = T_A) | web | web_async (people)
    kind: str = "default"
    beta: float = 1.0  # her rationality: P(first) = sigmoid(beta (S1 - S2))
    mistake_rate: float = 0.0  # probability of flipping a strict answer
    equal_margin: float = 0.0  # |S1 - S2| below this: "equally good" (0.5)
    skip_threshold: Any = None  # max(S1, S2) below this: she skips the pair
    myopic_discount: float = 1.0  # weight gamma^(k-1-t) of a segment's steps: < 1 remembers the end best
    deterministic: bool = False  # answer by the more likely choice instead of sampling
    # default only: her belief T_H as a mapping ({terrain: ..., pit_fear: ...}) or a yaml file holding
    # one; null: the domain's shipped configs/belief/<domain>.yaml (a layout of your own needs this)
    belief: Any = None
    web: WebConfig = field(default_factory=WebConfig)


@dataclass
class CompareConfig:
    """Finished runs to measure against (eval.json gains win_rate_vs_sac and path distances)."""

    sac_run: Any = None  # a SAC run folder (its eval_trajectories.pt)
    expected_run: Any = None  # a world=human run folder (its expected_trajectories.pt)


@dataclass
class PreferenceRecipeConfig(RecipeConfig):
    """Recipes that learn from a human: EPS and DRLHP."""

    lam: float = 1.0  # the reconciliation knob lambda >= 0
    # lambda over training: constant | warmup (0 at frame 0 up to lam at frame lam_warmup) | auto
    # (a dual variable from lam, held to a return budget at every evaluation: DualLambda)
    lam_schedule: str = "constant"
    lam_warmup: int = 0  # the warm-up's length in frames (lam_schedule=warmup; 1 to frames)
    lam_warmup_shape: str = "linear"  # linear | cosine (a half cosine: slow start, slow end)
    # lam_schedule=auto: the share of compare.sac_run's evaluation return given up for her, in (0, 1)
    lam_budget: float = 0.0
    # lam_schedule=auto: lambda holds at lam until the task is learned, then the dual steps:
    lam_hold_evals: int = 3  # evaluations in a row that must succeed at least lam_hold_success (>= 1)
    lam_hold_success: float = 0.9  # the success rate that counts toward lam_hold_evals, in (0, 1]
    # weight of r_A in r~ = task_weight * r_A + lam * u_norm: 1 for EPS, 0 for DRLHP (u alone)
    task_weight: float = 1.0
    human: HumanConfig = field(default_factory=HumanConfig)
    oracle: bool = False  # use the exact u_H instead of learning it
    preferences: PreferenceConfig = field(default_factory=PreferenceConfig)
    compare: CompareConfig = field(default_factory=CompareConfig)


@dataclass
class PolicyShapingConfig(RecipeConfig):
    """Policy shaping: two trained runs combined at every step; nothing is trained."""

    sac_run: str = MISSING  # run folder (or checkpoint) of SAC on r_A: pi_A
    drlhp_run: str = MISSING  # run folder (or checkpoint) of DRLHP: pi_H
    human: HumanConfig = field(default_factory=HumanConfig)  # scores explicability
    compare: CompareConfig = field(default_factory=CompareConfig)


def register_schema() -> None:
    """Stores ``recipe_schema``, ``preference_schema`` and ``policy_shaping_schema`` for defaults lists."""
    ConfigStore.instance().store(name="recipe_schema", node=RecipeConfig)
    ConfigStore.instance().store(name="preference_schema", node=PreferenceRecipeConfig)
    ConfigStore.instance().store(name="policy_shaping_schema", node=PolicyShapingConfig)


SCHEMAS = {"sac": RecipeConfig, "expected": RecipeConfig, "eps": PreferenceRecipeConfig,
           "drlhp": PreferenceRecipeConfig, "policy_shaping": PolicyShapingConfig}


def _schema_of(cfg: DictConfig) -> type:
    """The schema of the config's ``method`` (each recipe's yaml sets it)."""
    if cfg.method not in SCHEMAS:
        raise ConfigError(f"method={cfg.method!r} is not allowed; allowed: {sorted(SCHEMAS)}")
    return SCHEMAS[cfg.method]


def _positive(key: str, value: Any, allow_zero: bool = False) -> None:
    ok = value >= 0 if allow_zero else value > 0
    if not ok:
        allowed = "a non-negative number" if allow_zero else "a positive number"
        raise ConfigError(f"{key}={value!r} is not allowed; allowed: {allowed}")


INFINITY_ALLOWED = ("human.beta",)  # beta=inf (with deterministic) is a perfectly rational labeler


def _check_finite(node: Any, prefix: str = "") -> None:
    """Every number in the config is finite: a NaN or inf would train silently to nonsense."""
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, float) and not math.isfinite(value) and not (
                math.isinf(value) and value > 0 and name in INFINITY_ALLOWED):
            raise ConfigError(f"{name}={value} is not allowed; allowed: a finite number")
        _check_finite(value, name)


def _check_known_keys(cfg: DictConfig, schema: type, prefix: str = "") -> None:
    """Rejects keys the schema lacks (hydra lets ``+key=value`` add them)."""
    known = {f.name: f for f in fields(schema)}
    for key in cfg:
        if key not in known:
            raise ConfigError(
                f"{prefix}{key} is not a config key; allowed: {sorted(known)}"
            )
        sub = known[key].type
        sub = globals().get(sub, sub) if isinstance(sub, str) else sub
        if is_dataclass(sub) and isinstance(cfg[key], DictConfig):
            _check_known_keys(cfg[key], sub, f"{prefix}{key}.")


def validate(cfg: DictConfig, schema: type | None = None) -> Domain:
    """Checks keys, ranges and consistency of a composed config against ``schema`` (the recipe's;
    by default the one of ``cfg.method``); returns the parsed domain."""
    schema = schema or _schema_of(cfg)
    _check_known_keys(cfg, schema)
    _check_finite(OmegaConf.to_container(cfg, resolve=True))
    preference = issubclass(schema, PreferenceRecipeConfig)
    shaping = issubclass(schema, PolicyShapingConfig)
    if cfg.world not in WORLDS:
        raise ConfigError(f"world={cfg.world!r} is not allowed; allowed: {list(WORLDS)}")
    for key in ("seed", "eval.seed"):
        value = OmegaConf.select(cfg, key)
        if not 0 <= value < 2**32:
            raise ConfigError(f"{key}={value} is not allowed; allowed: an integer in [0, 2**32 - 1]")
    _positive("frames", cfg.frames)
    _positive("collect.num_envs", cfg.collect.num_envs)
    _positive("collect.frames_per_batch", cfg.collect.frames_per_batch)
    _positive("collect.init_random_frames", cfg.collect.init_random_frames, allow_zero=True)
    if not 0.0 <= cfg.collect.exploring_starts <= 1.0:
        raise ConfigError(
            f"collect.exploring_starts={cfg.collect.exploring_starts} is not allowed; allowed: [0, 1]"
        )
    if cfg.collect.frames_per_batch % cfg.collect.num_envs:
        raise ConfigError(
            f"collect.frames_per_batch={cfg.collect.frames_per_batch} is not allowed; allowed: a "
            f"multiple of collect.num_envs={cfg.collect.num_envs}"
        )
    if cfg.frames % cfg.collect.frames_per_batch:
        raise ConfigError(
            f"frames={cfg.frames} is not allowed; allowed: a multiple of "
            f"collect.frames_per_batch={cfg.collect.frames_per_batch}"
        )
    for key in ("lr", "batch_size", "buffer_size"):
        _positive(f"sac.{key}", cfg.sac[key])
    _positive("sac.updates_per_frame", cfg.sac.updates_per_frame, allow_zero=True)
    if not 0 < cfg.sac.gamma <= 1:
        raise ConfigError(f"sac.gamma={cfg.sac.gamma} is not allowed; allowed: (0, 1]")
    if not 0 < cfg.sac.tau <= 1:
        raise ConfigError(f"sac.tau={cfg.sac.tau} is not allowed; allowed: (0, 1]")
    if not cfg.sac.hidden or any(h <= 0 for h in cfg.sac.hidden):
        raise ConfigError(f"sac.hidden={list(cfg.sac.hidden)} is not allowed; allowed: positive widths")
    if cfg.sac.compile:
        if cfg.sac.compile not in torch._dynamo.list_backends(exclude_tags=()):
            raise ConfigError(
                f"sac.compile={cfg.sac.compile!r} is not allowed; allowed: null or a torch.compile "
                f"backend such as {', '.join(['aot_eager', *torch._dynamo.list_backends()])}"
            )
    if cfg.sac.updater not in SAC_UPDATERS:
        raise ConfigError(f"sac.updater={cfg.sac.updater!r} is not allowed; allowed: {list(SAC_UPDATERS)}")
    if cfg.sac.updater == "stacked" and cfg.sac.compile:
        raise ConfigError(f"sac.compile={cfg.sac.compile!r} is not allowed with sac.updater=stacked; "
                          "allowed: sac.compile=null, or sac.updater=torchrl (compile is for TorchRL's loss)")
    if cfg.sac.bf16 not in BF16_MODES:
        raise ConfigError(f"sac.bf16={cfg.sac.bf16!r} is not allowed; allowed: {list(BF16_MODES)}")
    if cfg.sac.bf16 != "off" and (update := resolved_updater(cfg)) != "stacked":
        raise ConfigError(f"sac.bf16={cfg.sac.bf16!r} is not allowed with sac.updater={update!r}; "
                          "allowed: sac.bf16=off, or the stacked step (sac.updater=auto or stacked, "
                          "continuous actions, no sac.compile)")
    for key in ("episodes", "every"):
        _positive(f"eval.{key}", cfg.eval[key])
    _positive("checkpoint_every", cfg.checkpoint_every)
    _positive("threads", cfg.threads, allow_zero=True)
    if cfg.logger.backend not in BACKENDS:
        raise ConfigError(f"logger.backend={cfg.logger.backend!r} is not allowed; allowed: {list(BACKENDS)}")
    if cfg.logger.mode not in WANDB_MODES:
        raise ConfigError(f"logger.mode={cfg.logger.mode!r} is not allowed; allowed: {list(WANDB_MODES)}")
    if "compare" in cfg:
        for key, name in (("sac_run", "eval_trajectories.pt"), ("expected_run", "expected_trajectories.pt")):
            run = cfg.compare[key]
            if run and not (run_folder(run) / name).is_file():
                raise ConfigError(f"compare.{key}={run!r} is not allowed; allowed: a finished run folder "
                                  f"holding {name}")
    if shaping and cfg.human.kind not in ("default", "unbiased"):
        raise ConfigError(f"human.kind={cfg.human.kind!r} is not allowed for policy shaping's measures; "
                          "allowed: 'default', 'unbiased'")
    if preference:
        if not cfg.lam >= 0:
            raise ConfigError(f"lam={cfg.lam} is not allowed; allowed: lambda >= 0")
        try:
            LambdaSchedule(cfg.lam, cfg.lam_schedule, cfg.lam_warmup, cfg.lam_warmup_shape)
        except ValueError as err:
            raise ConfigError(str(err)) from err
        if cfg.lam_warmup > cfg.frames:
            raise ConfigError(f"lam_warmup={cfg.lam_warmup} is longer than the run (frames={cfg.frames}); "
                              "allowed: 1 to frames")
        _check_lam_budget(cfg)
        if not cfg.task_weight >= 0:
            raise ConfigError(f"task_weight={cfg.task_weight} is not allowed; allowed: >= 0 (1: EPS, 0: DRLHP)")
        if cfg.human.kind not in HUMAN_KINDS:
            raise ConfigError(f"human.kind={cfg.human.kind!r} is not allowed; allowed: {list(HUMAN_KINDS)}")
        web = cfg.human.web
        if not 0 <= web.port <= 65535:
            raise ConfigError(f"human.web.port={web.port} is not allowed; allowed: 0 (any free) to 65535")
        _positive("human.web.timeout_s", web.timeout_s, allow_zero=True)
        _positive("human.web.answers_per_pair", web.answers_per_pair)
        if cfg.preferences.selector not in SELECTORS:
            raise ConfigError(f"preferences.selector={cfg.preferences.selector!r} is not allowed; "
                              f"allowed: {list(SELECTORS)}")
        if cfg.preferences.model not in ("expectation", "bradley_terry"):
            raise ConfigError(f"preferences.model={cfg.preferences.model!r} is not allowed; "
                              "allowed: ['expectation', 'bradley_terry']")
        try:
            LabelerSettings(**{k: v for k, v in cfg.human.items() if k not in ("kind", "web", "belief")})
        except ValueError as err:
            raise ConfigError(f"human.{err}") from err
        if cfg.preferences.selector == "disagreement" and cfg.preferences.members < 2:
            raise ConfigError("preferences.selector='disagreement' needs preferences.members >= 2")
        _positive("preferences.members", cfg.preferences.members)
        if cfg.preferences.normalizer not in SPREADS:
            raise ConfigError(f"preferences.normalizer={cfg.preferences.normalizer!r} is not allowed; "
                              f"allowed: {list(SPREADS)}")
        if cfg.preferences.normalizer_steps not in STEPS:
            raise ConfigError(f"preferences.normalizer_steps={cfg.preferences.normalizer_steps!r} is not "
                              f"allowed; allowed: {list(STEPS)}")
        _positive("preferences.pessimism", cfg.preferences.pessimism, allow_zero=True)
        if cfg.preferences.bound not in BOUND_CHOICES:
            raise ConfigError(f"preferences.bound={cfg.preferences.bound!r} is not allowed; "
                              f"allowed: {list(BOUND_CHOICES)}")
        if cfg.preferences.bound_steps not in STEPS:
            raise ConfigError(f"preferences.bound_steps={cfg.preferences.bound_steps!r} is not allowed; "
                              f"allowed: {list(STEPS)}")
        if cfg.preferences.bound == "task_reward" and cfg.task_weight == 0:
            raise ConfigError(f"preferences.bound={cfg.preferences.bound!r} is not allowed for "
                              f"method={cfg.method!r} with task_weight=0 (it needs r_A in the reward, "
                              "R_H = r_A); "
                              "allowed: 'none'")
        if cfg.preferences.pessimism > 0 and cfg.preferences.members < 2:
            raise ConfigError("preferences.pessimism > 0 needs preferences.members >= 2")
        if cfg.preferences.bf16 not in BF16_MODES:
            raise ConfigError(f"preferences.bf16={cfg.preferences.bf16!r} is not allowed; "
                              f"allowed: {list(BF16_MODES)}")
        if cfg.preferences.bf16 != "off" and cfg.oracle:
            raise ConfigError(f"preferences.bf16={cfg.preferences.bf16!r} is not allowed with oracle=true "
                              "(the oracle fits nothing); allowed: preferences.bf16=off")
    try:
        torch.device(cfg.device)
    except RuntimeError as err:
        raise ConfigError(f"device={cfg.device!r} is not a torch device ({err})") from err
    if torch.device(cfg.device).type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device!r} is not available; allowed here: 'cpu'")
    return _check_domain(cfg, domain_of(cfg), preference, shaping)


def _check_domain(cfg: DictConfig, domain: Domain, preference: bool, shaping: bool) -> Domain:
    """What the config asks that the domain cannot do (``domain.unsupported`` names why)."""
    name, why = domain.name, domain.unsupported

    def refuse(asked: str, feature: str, allowed: str) -> None:
        reason = why.get(feature, "the domain does not offer it")
        raise ConfigError(f"{asked} is not allowed for domain={name} ({reason}); allowed: {allowed}")

    if domain.discrete_actions and cfg.sac.updater == "stacked":
        raise ConfigError(f"sac.updater='stacked' is not allowed on domain={name} (discrete actions: "
                          "DiscreteSACLoss does not stack); allowed: auto, torchrl")
    if shaping and "policy_shaping" in why:
        refuse(f"domain={name}", "policy_shaping", "a navigation layout (d1, d2, d3, d4)")
    if preference and cfg.oracle and "oracle" in why:
        refuse("oracle=true", "oracle", "oracle=false")
    if "human" in cfg and cfg.human.kind in ("web", "web_async") and "people" in why:
        refuse(f"human.kind={cfg.human.kind!r}", "people", "'default', 'unbiased'")
    if preference and cfg.preferences.bound == "task_reward" and not domain.human_reward_is_task_reward:
        refuse(f"preferences.bound={cfg.preferences.bound!r}", "task_reward_bound", "'none'")
    if "compare" in cfg and (cfg.compare.sac_run or cfg.compare.expected_run) and "paths" in why:
        refuse("compare.*", "paths", "null")
    return domain
