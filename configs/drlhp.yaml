# DRLHP: SAC on a Bradley-Terry reward learned by an ensemble, queries by its disagreement,
# no task reward (r~ = lam * r^_norm).   python recipes/drlhp.py domain=d1 seed=0
defaults:
  - preference_schema
  - domain: d1
  - human: default
  - logger: wandb
  - override hydra/job_logging: stdout
  - _self_

method: drlhp
seed: 0
frames: 30000
lam: 1.0
task_weight: 0.0  # r~ = lam * r^_norm: the learned reward alone
oracle: false
preferences:
  model: bradley_terry
  members: 3
  selector: disagreement
  # Christiano et al. normalise the learned reward to a fixed spread. With the reward alone
  # (no r_A to carry the pit's -100), keeping the learned scale ("shift") walks into the pit:
  # saturated labels learn the pit only as "bad enough".
  normalizer: affine
  # Its statistics over every step, as measured; EPS takes them over non-terminal steps.
  normalizer_steps: all
run_dir: runs/${method}/${domain.name}/seed${seed}

# hydra writes nothing: the run writes its checked config (config.yaml) into run_dir
# itself, after every check passed, so a refused command leaves the folder as it was. A sweep
# (-m) writes only its multirun.yaml, into runs/sweeps/<time>/; each job has its own run_dir.
hydra:
  run:
    dir: .
  sweep:
    dir: runs/sweeps/${now:%Y-%m-%d_%H-%M-%S}
    subdir: .
  job:
    chdir: false
  output_subdir: null
