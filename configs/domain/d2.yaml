# D2 (appendix A.1): as D1 with the pit one block lower: a corridor opens above it,
# so there are two ways round the pit to the goal.
# Magnitudes: chosen with the exact u_H before any learner (speed <= 0.5/step, noise 0.05, progress scale 10).
name: d2
size: 7
start: [1, 1]
goal: {x: [5, 5], y: [5, 5]}
pit: {x: [2, 4], y: [3, 4]}
walls: []
floor: {speed_factor: 1.0, noise: 0.05}
terrain: []
v_max: 0.5
start_noise: 0.1
horizon: 50
progress_scale: 10.0
living_reward: -1.0
goal_reward: 100.0
pit_reward: -100.0
