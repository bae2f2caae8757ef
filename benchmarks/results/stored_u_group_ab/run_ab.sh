#!/bin/bash
# A/B: the D1 seed-0 learned- and oracle-EPS lambda groups (5 members, 30k frames, bf16) on the code before
# (per-sample u^_H) and after (u stored on insert) the cached-surrogate change, side by side.
PY=.venv/bin/python
(cd ../ab_code_old && OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=../ab_code_old $PY benchmarks/reproduce.py --methods sac expected eps eps_oracle --domains d1 --seeds 0 --stack --bf16 --local --out ../ab/old > ../ab/old.log 2>&1) &
(cd ../dev_branch && OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 PYTHONPATH=../dev_branch $PY benchmarks/reproduce.py --methods sac expected eps eps_oracle --domains d1 --seeds 0 --stack --bf16 --local --out ../ab/new > ../ab/new.log 2>&1) &
wait
date
