method: sac
domain:
  name: d4
  size: 7
  start:
  - 1
  - 5
  goal:
    x:
    - 5
    - 5
    y:
    - 1
    - 1
  pit:
    x:
    - 5
    - 5
    y:
    - 5
    - 5
  walls:
  - x:
    - 2
    - 4
    y:
    - 2
    - 3
  floor:
    speed_factor: 1.0
    noise: 0.05
  terrain:
  - name: ice
    x:
    - 1
    - 5
    y:
    - 4
    - 5
    speed_factor: 1.0
    noise: 0.05
  - name: sand
    x:
    - 1
    - 1
    y:
    - 1
    - 3
    speed_factor: 0.85
    noise: 0.05
  - name: sand
    x:
    - 2
    - 4
    y:
    - 1
    - 1
    speed_factor: 0.85
    noise: 0.05
  v_max: 0.5
  start_noise: 0.1
  horizon: 50
  progress_scale: 10.0
  living_reward: -1.0
  goal_reward: 100.0
  pit_reward: -100.0
world: agent
seed: 0
frames: 30000
device: cpu
threads: 1
keep_freed_memory: true
run_dir: runs/lam34/sac_d4_seed0
resume: null
overwrite: false
checkpoint_every: 5000
logger:
  backend: none
  mode: offline
  project: eps_torchrl
  group: null
  tags: []
collect:
  num_envs: 8
  frames_per_batch: 200
  init_random_frames: 2000
  exploring_starts: 0.5
sac:
  gamma: 0.99
  tau: 0.005
  lr: 0.0003
  hidden:
  - 256
  - 256
  alpha_init: 1.0
  target_entropy: auto
  target_entropy_weight: 0.3
  batch_size: 256
  buffer_size: 100000
  updates_per_frame: 1.0
  compile: null
  updater: auto
  bf16: 'off'
eval:
  episodes: 100
  every: 5000
  seed: 12345
