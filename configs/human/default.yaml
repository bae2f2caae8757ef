# The domain's default synthetic human: her belief comes from configs/belief/<domain>.yaml.
# Labeler settings (any can be overridden: human.beta=2 human.mistake_rate=0.1).
kind: default
beta: 1.0
mistake_rate: 0.0
equal_margin: 0.0
skip_threshold: null
myopic_discount: 1.0
deterministic: false
