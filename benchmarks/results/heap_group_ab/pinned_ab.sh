#!/bin/bash
# Two 5-member D1 seed-0 lambda groups (bf16, $FR frames) side by side, each pinned to one core.
#   $1 tag  $2 code dir A  $3 env A ("" or MALLOC vars)  $4 overrides A  $5..$7 the same for B
# glibc reads MALLOC_TRIM_THRESHOLD_/MALLOC_MMAP_THRESHOLD_ at start: what keep_freed_memory()
# sets from inside, usable on code that predates it.
FR=${FR:-8000}; ORACLE=${ORACLE:-true}
run() { # $1 out $2 code $3 env $4 overrides $5 cpu
  rm -rf runs/tmp/hab/$1
  (cd $2 && env OMP_NUM_THREADS=1 PYTHONPATH=$2 $3 taskset -c $5 /usr/bin/time -f "$1 cpu$5 %e s %R minor faults" .venv/bin/python recipes/stacked.py eps_sac --bf16 --checkpoint runs/tmp/hab/$1/g.pt \
   --member "lam=0 run_dir=runs/tmp/hab/$1/l0 logger=csv" --member "lam=0.5 run_dir=runs/tmp/hab/$1/l05 logger=csv" --member "lam=1 run_dir=runs/tmp/hab/$1/l1 logger=csv" \
   --member "lam=2 run_dir=runs/tmp/hab/$1/l2 logger=csv" --member "lam=3 run_dir=runs/tmp/hab/$1/l3 logger=csv" -- domain=d1 seed=0 oracle=$ORACLE frames=$FR $4 > runs/tmp/hab_$1.log 2>&1)
}
run A_$1 "$2" "$3" "$4" 0 & run B_$1 "$5" "$6" "$7" 1 & wait
grep -h " minor faults$" runs/tmp/hab_A_$1.log runs/tmp/hab_B_$1.log
