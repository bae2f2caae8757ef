# SAC on the true task reward r_A. Every key is overridable: python recipes/sac.py domain=d3 frames=40000
defaults:
  - recipe_schema
  - domain: d1
  - logger: wandb
  - override hydra/job_logging: stdout
  - _self_

method: sac
seed: 0
frames: 30000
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
