# $1 frames, $2 cpu for old, $3 cpu for new, $4 tag
run() { # $1 code dir, $2 out, $3 cpu
  cd $1 && OMP_NUM_THREADS=1 PYTHONPATH=$1 taskset -c $3 /usr/bin/time -f "$2 cpu$3 %e s" .venv/bin/python recipes/stacked.py eps_sac --bf16 --checkpoint runs/tmp/oab/$2/g.pt \
   --member "lam=0 run_dir=runs/tmp/oab/$2/l0 logger=csv" --member "lam=0.5 run_dir=runs/tmp/oab/$2/l05 logger=csv" --member "lam=1 run_dir=runs/tmp/oab/$2/l1 logger=csv" \
   --member "lam=2 run_dir=runs/tmp/oab/$2/l2 logger=csv" --member "lam=3 run_dir=runs/tmp/oab/$2/l3 logger=csv" -- domain=d1 seed=0 oracle=true frames=$FR > runs/tmp/oab_$2.log 2>&1
}
FR=$1; rm -rf runs/tmp/oab
run ../ab_code_old old$4 $2 & run ../dev new$4 $3 & wait
grep -h " s$" runs/tmp/oab_old$4.log runs/tmp/oab_new$4.log
