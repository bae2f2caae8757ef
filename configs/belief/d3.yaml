# D3 (appendix A.1): she believes the agent slips on ice (spread 0.6), more so near the pit,
# and that sand is as easy as plain floor (speed factor 1.0). R_H = r_A. (chosen with the exact u_H before learning)
belief:
  terrain:
    ice: {noise: 0.6}
    sand: {speed_factor: 1.0, noise: 0.05}
  pit_fear: {amplitude: 0.5, length: 1.0}
