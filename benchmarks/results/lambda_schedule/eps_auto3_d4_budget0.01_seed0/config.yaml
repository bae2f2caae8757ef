method: eps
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
run_dir: runs/lam34/eps_auto3_d4_budget0.01_seed0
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
  every: 1000
  seed: 12345
lam: 2.0
lam_schedule: auto
lam_warmup: 0
lam_warmup_shape: linear
lam_budget: 0.01
task_weight: 1.0
human:
  kind: default
  beta: 1.0
  mistake_rate: 0.0
  equal_margin: 0.0
  skip_threshold: null
  myopic_discount: 1.0
  deterministic: false
  belief: null
  web:
    host: 127.0.0.1
    port: 8765
    token: null
    timeout_s: 600.0
    db: null
    answers_per_pair: 1
oracle: false
preferences:
  segment_length: 10
  queries: 1500
  pairs_per_query: 150
  candidates: 500
  query_every: 2000
  start_after: 2000
  dynamics_steps: 20
  reward_epochs: 20
  reward_lr: 0.001
  normalizer_samples: 4096
  normalizer: shift
  normalizer_steps: nonterminal
  model: expectation
  members: 1
  selector: entropy
  recent_frames: 0
  pessimism: 0.0
  bound: auto
  bound_steps: nonterminal
  bf16: 'off'
compare:
  sac_run: runs/lam34/sac_d4_seed0
  expected_run: null
