# The driving domain (appendix A.2; needs the highway extra). The agents learn and are tested on
# sleet, their real road; the raters believe the dry road (she expects braking to bite).
# The task reward's importance ratings are the training panel's mean ratings.
name: highway
kind: driving
train_road: sleet
eval_road: sleet
scenario: {}   # overrides of the scenario, e.g. {vehicles_count: 6, lead_deceleration: 7.0}
raters: {train: 15, test: 15, seed: 0}
