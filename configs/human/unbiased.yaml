# An unbiased human: her belief is the true dynamics (T_H = T_A), R_H = r_A.
# Labeler settings (any can be overridden: human.beta=2 human.mistake_rate=0.1).
kind: unbiased
beta: 1.0
mistake_rate: 0.0
equal_margin: 0.0
skip_threshold: null
myopic_discount: 1.0
deterministic: false
