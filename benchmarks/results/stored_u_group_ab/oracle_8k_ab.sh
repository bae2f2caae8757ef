run() { # $1 code dir, $2 out
  cd $1 && OMP_NUM_THREADS=1 PYTHONPATH=$1 /usr/bin/time -f "$2 %e s" .venv/bin/python recipes/stacked.py eps_sac --bf16 --checkpoint runs/tmp/oab/$2/g.pt \
   --member "lam=0 run_dir=runs/tmp/oab/$2/l0 logger=csv" --member "lam=0.5 run_dir=runs/tmp/oab/$2/l05 logger=csv" --member "lam=1 run_dir=runs/tmp/oab/$2/l1 logger=csv" \
   --member "lam=2 run_dir=runs/tmp/oab/$2/l2 logger=csv" --member "lam=3 run_dir=runs/tmp/oab/$2/l3 logger=csv" -- domain=d1 seed=0 oracle=true frames=$3 > runs/tmp/oab_$2.log 2>&1
}
run ../ab_code_old old $1 & run ../dev new $1 & wait
grep -h " s$" runs/tmp/oab_old.log runs/tmp/oab_new.log; grep -h "for the group" runs/tmp/oab_old.log runs/tmp/oab_new.log | sed 's/.*eps d1/eps d1/' | cut -c1-120
