# D4 (appendix A.1): D3 with maneuverable sand. Two roads from the top-left start to the bottom-right goal, split by an
# impassable block. The top road (rows 4-5) is ice with the pit at its right end; the left
# road (column 1, then row 1) is sand, which only slows the agent (speed factor 0.85).
# Magnitudes: chosen with the exact u_H before any learner (speed <= 0.5/step, floor and ice noise 0.05).
name: d4
size: 7
start: [1, 5]
goal: {x: [5, 5], y: [1, 1]}
pit: {x: [5, 5], y: [5, 5]}
walls:
  - {x: [2, 4], y: [2, 3]}
floor: {speed_factor: 1.0, noise: 0.05}
terrain:
  - {name: ice, x: [1, 5], y: [4, 5], speed_factor: 1.0, noise: 0.05}
  - {name: sand, x: [1, 1], y: [1, 3], speed_factor: 0.85, noise: 0.05}
  - {name: sand, x: [2, 4], y: [1, 1], speed_factor: 0.85, noise: 0.05}
v_max: 0.5
start_noise: 0.1
horizon: 50
progress_scale: 10.0
living_reward: -1.0
goal_reward: 100.0
pit_reward: -100.0
