# D1 (appendix A.1): she believes the agent's motion gets much noisier near the pit and is
# steady far from it. Spread: floor noise 0.05 + 0.5 * exp(-d_pit / 1.0) (chosen with the exact u_H; a decay
# length of 0.5 or less makes EPS collapse onto her path by lambda ~ 1). R_H = r_A.
belief:
  terrain: {}
  pit_fear: {amplitude: 0.5, length: 1.0}
