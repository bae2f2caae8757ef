# SAC on the true task reward r_A. Every key is overridable: python recipes/sac.py domain=d3 frames=40000
defaults:
  - recipe_schema
  - domain: d1
  - logger: wandb
  - _self_

method: sac
seed: 0
frames: 30000
run_dir: runs/${method}/${domain.name}/seed${seed}

hydra:
  run:
    dir: ${run_dir}
  job:
    chdir: false
  output_subdir: .hydra
