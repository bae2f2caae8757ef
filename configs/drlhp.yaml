# DRLHP: SAC on a Bradley-Terry reward learned by an ensemble, queries by its disagreement,
# no task reward (r~ = lam * r^_norm).   python recipes/drlhp.py domain=d1 seed=0
defaults:
  - preference_schema
  - domain: d1
  - human: default
  - logger: wandb
  - _self_

method: drlhp
seed: 0
frames: 30000
lam: 1.0
oracle: false
preferences:
  model: bradley_terry
  members: 3
  selector: disagreement
run_dir: runs/${method}/${domain.name}/seed${seed}

hydra:
  run:
    dir: ${run_dir}
  job:
    chdir: false
  output_subdir: .hydra
