"""Policy shaping (Griffith et al. 2013) on a navigation domain: pi ∝ pi_A x pi_H at every step.

    python recipes/sac.py domain=d3 && python recipes/drlhp.py domain=d3
    python recipes/policy_shaping.py domain=d3     # sac_run= and drlhp_run= default to those runs

``pi_A`` is the SAC actor (task reward), ``pi_H`` the DRLHP actor (the human's learned taste);
their pre-squash Gaussians are multiplied (precision-weighted) by
``eps_torchrl.modules.PolicyShaping``. Nothing is trained: the recipe evaluates the product
with the same deterministic episodes and measures as every other method. Where the two
modes disagree (D3) the product lands between them, which is the baseline's expected failure.
"""

from __future__ import annotations

import time

import hydra
from omegaconf import DictConfig

from eps_torchrl.evaluation.measures import her_measures
from eps_torchrl.evaluation.rollouts import episode_metrics, run_episodes
from eps_torchrl.modules import PolicyShaping
from eps_torchrl.training.config import PolicyShapingConfig, register_schema
from eps_torchrl.training.preference_outputs import belief_of
from eps_torchrl.training.run import cli_main, prepare_run, run_cli, write_results
from eps_torchrl.training.trained import load_trained_actor

register_schema()


def train_policy_shaping(cfg: DictConfig) -> dict:
    """Loads both actors, evaluates their product, writes eval.json, paths.png and trajectories."""
    start = time.perf_counter()
    setup = prepare_run(cfg, PolicyShapingConfig)
    domain = setup.domain
    actor_a = load_trained_actor(cfg.sac_run, domain, key="sac_run")  # pi_A: SAC on r_A
    actor_h = load_trained_actor(cfg.drlhp_run, domain, key="drlhp_run")  # pi_H: DRLHP on her taste
    env = domain.make_eval_env(cfg.eval.episodes, cfg.eval.seed, device=cfg.device)
    policy = PolicyShaping(actor_a, actor_h, env.action_spec_unbatched)
    episodes = run_episodes(env, policy, domain.horizon)
    human = domain.human(cfg.human.kind, cfg.seed, belief=belief_of(cfg))
    extra = {"frames": 0, "updates": 0, "wall_seconds": round(time.perf_counter() - start, 2),
             "sac_run": str(cfg.sac_run), "drlhp_run": str(cfg.drlhp_run), "human": cfg.human.kind,
             "measured_with": human.name}
    measure = her_measures(human, cfg.compare.sac_run, cfg.compare.expected_run)
    return write_results(setup, cfg.method, cfg.seed, episode_metrics(episodes), episodes, extra, measure,
                         policy=policy, eval_seed=cfg.eval.seed)


@hydra.main(config_path="../configs", config_name="policy_shaping", version_base="1.3")
def main(cfg: DictConfig) -> None:
    run_cli(train_policy_shaping, cfg, lambda r: (
        f"policy shaping {r['domain']} seed {r['seed']}: return {r['return_mean']:.1f}, "
        f"success {r['success_rate']:.0%}, explicability {r['explicability']:.1f}"))


if __name__ == "__main__":
    cli_main(main)
