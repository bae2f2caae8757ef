# Policy shaping: act with pi ∝ pi_A x pi_H, pi_A from a SAC run and pi_H from a DRLHP run on
# the same domain; evaluates the combination (nothing is trained).
#   python recipes/policy_shaping.py domain=d1 sac_run=runs/sac/d1/seed0 drlhp_run=runs/drlhp/d1/seed0
defaults:
  - policy_shaping_schema
  - domain: d1
  - human: default
  - logger: none
  - override hydra/job_logging: stdout
  - _self_

method: policy_shaping
seed: 0
frames: 200
sac_run: runs/sac/${domain.name}/seed${seed}
drlhp_run: runs/drlhp/${domain.name}/seed${seed}
compare:
  sac_run: ${sac_run}  # win rate and path distance against the SAC run it combines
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
