# EPS (Algorithm 1): SAC on r_A + lam * u_H, u_H learned from the synthetic human's
# expectation preferences read through the learned dynamics T^_A.
#   python recipes/eps_sac.py domain=d1 lam=1.0 human=unbiased human.beta=2 oracle=true
defaults:
  - preference_schema
  - domain: d1
  - human: default
  - logger: wandb
  - override hydra/job_logging: stdout
  - _self_

method: eps
seed: 0
frames: 30000
lam: 1.0
task_weight: 1.0  # r~ = r_A + lam * u_norm
oracle: false
run_dir: runs/${method}/${domain.name}/lam${lam}_seed${seed}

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
