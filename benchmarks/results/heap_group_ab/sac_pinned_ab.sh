#!/bin/bash
# Two SAC seed groups (D1 seeds 0-2, bf16, $FR frames) side by side, one pinned to each core.
#   $1 tag  $2 overrides A (core 0)  $3 overrides B (core 1)   (this checkout's code for both: run it from the checkout)
FR=${FR:-8000}
run() { # $1 out $2 overrides $3 cpu
  rm -rf runs/tmp/hab/$1
  OMP_NUM_THREADS=1 PYTHONPATH=$(pwd) taskset -c $3 /usr/bin/time -f "$1 cpu$3 %e s %R minor faults" .venv/bin/python recipes/stacked.py sac --bf16 --checkpoint runs/tmp/hab/$1/g.pt \
   --member "seed=0 run_dir=runs/tmp/hab/$1/s0 logger=csv" --member "seed=1 run_dir=runs/tmp/hab/$1/s1 logger=csv" \
   --member "seed=2 run_dir=runs/tmp/hab/$1/s2 logger=csv" -- domain=d1 frames=$FR $2 > runs/tmp/hab_$1.log 2>&1
}
run A_$1 "$2" 0 & run B_$1 "$3" 1 & wait
grep -h " minor faults$" runs/tmp/hab_A_$1.log runs/tmp/hab_B_$1.log
