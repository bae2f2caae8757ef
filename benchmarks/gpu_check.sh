#!/usr/bin/env bash
# What one GPU makes of the library, in one command, written to $OUT/gpu_check.json:
#   tests  the fast test suite with CUDA available;
#   lone   one EPS run (D1, lambda 1, seed 0) on $DEVICE and on the CPU, CHECK_FRAMES frames each;
#   group  a K = 15 stacked group (D1, lambda 0-3 x seeds 0-2) the same way;
#   grid   the whole grid as stacked groups (each domain's runs as a few groups) on $DEVICE.
#
#   bash benchmarks/gpu_check.sh                                    # on a machine with one GPU
#   DEVICE=cpu CHECK_FRAMES=3000 GRID_ARGS="--domains d1 --seeds 0 --lams 0 1 --frames 3000" \
#       STAGES="lone group grid" OUT=runs/gpu_check_dry bash benchmarks/gpu_check.sh   # a dry run on a CPU
#
# Settings (environment): DEVICE (cuda), STAGES ("tests lone group grid"), CHECK_FRAMES (6000),
# GRID_ARGS (extra eps-reproduce arguments, e.g. "--frames 12000"), OUT (runs/gpu_check),
# PYTHON (python: the environment the library is installed in).
# Each stage's log is $OUT/<stage>_<device>.log; a stage that fails is recorded, and the rest still run.
set -uo pipefail
cd "$(dirname "$0")/.."
DEVICE=${DEVICE:-cuda}
STAGES=${STAGES:-tests lone group grid}
CHECK_FRAMES=${CHECK_FRAMES:-6000}
GRID_ARGS=${GRID_ARGS:-}
OUT=${OUT:-runs/gpu_check}
PYTHON=${PYTHON:-python}
for stage in $STAGES; do  # refuse a typo before any stage spends its time
  case $stage in tests|lone|group|grid) ;; *) echo "unknown stage $stage; allowed: tests lone group grid" >&2; exit 2 ;; esac
done
mkdir -p "$OUT"
TIMES="$OUT/times.tsv"
: > "$TIMES"

timed() {  # timed <stage> <device> <command...>: runs it, logs it, notes its wall and exit code
  local stage=$1 device=$2; shift 2
  local start end rc
  start=$(date +%s.%N)
  "$@" > "$OUT/${stage}_${device}.log" 2>&1
  rc=$?
  end=$(date +%s.%N)
  printf "%s\t%s\t%s\t%s\n" "$stage" "$device" "$(awk "BEGIN{print $end - $start}")" "$rc" >> "$TIMES"
  echo "$stage on $device: exit $rc, $(awk "BEGIN{print $end - $start}") s"
}

devices=("$DEVICE")
[ "$DEVICE" != "cpu" ] && devices+=("cpu")  # the CPU numbers beside the GPU's

for stage in $STAGES; do
  case $stage in
    tests) timed tests "$DEVICE" "$PYTHON" -m pytest -q ;;
    lone)
      for d in "${devices[@]}"; do
        rm -rf "$OUT/lone_$d"
        timed lone "$d" "$PYTHON" recipes/eps_sac.py domain=d1 lam=1 seed=0 device="$d" frames="$CHECK_FRAMES" \
          eval.every="$CHECK_FRAMES" logger=csv run_dir="$OUT/lone_$d"
      done ;;
    group)
      for d in "${devices[@]}"; do
        rm -rf "$OUT/group_$d"
        members=()  # D1, lambda 0-3 x seeds 0-2
        for lam in 0 0.5 1 2 3; do for seed in 0 1 2; do
          members+=(--member "lam=$lam seed=$seed run_dir=$OUT/group_$d/lam${lam}_seed${seed}")
        done; done
        timed group "$d" "$PYTHON" recipes/stacked.py eps_sac "${members[@]}" -- domain=d1 \
          device="$d" frames="$CHECK_FRAMES" eval.every="$CHECK_FRAMES" logger=csv
      done ;;
    grid)
      rm -rf "$OUT/grid_$DEVICE"  # a fresh grid: a rerun would skip the finished runs and time less
      # shellcheck disable=SC2086  # GRID_ARGS is a list of arguments
      timed grid "$DEVICE" "$PYTHON" -m eps_torchrl.reproduction --stack --stack-seeds --stack-sweep-seeds \
        --stack-domains --local --device "$DEVICE" --out "$OUT/grid_$DEVICE" $GRID_ARGS ;;
  esac
done

"$PYTHON" - "$OUT" "$DEVICE" "$CHECK_FRAMES" <<'EOF'
"""Gathers the stages' walls, exit codes and results into gpu_check.json."""
import json
import sys
from pathlib import Path

import torch

from eps_torchrl.utils.cpu import cpu_record

out, device, frames = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
result = {"device": device, "check_frames": frames, "cpu": cpu_record(), "torch": torch.__version__,
          "cuda": torch.version.cuda, "gpu": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
          "stages": {}}
for line in (out / "times.tsv").read_text().splitlines():
    stage, on, wall, rc = line.split("\t")
    entry = {"wall_s": round(float(wall), 1), "exit_code": int(rc)}
    log = (out / f"{stage}_{on}.log").read_text(errors="replace").strip().splitlines()
    entry["last_line"] = log[-1][-300:] if log else ""
    if stage in ("lone", "group"):
        evals = [json.loads(p.read_text()) for p in sorted((out / f"{stage}_{on}").rglob("eval.json"))]
        entry["runs"] = len(evals)
        for key in ("return_mean", "success_rate"):  # over the runs (one when lone)
            values = [e[key] for e in evals if isinstance(e.get(key), (int, float))]
            entry[key] = round(sum(values) / len(values), 3) if values else None
    if stage == "grid":
        entry["finished_runs"] = len(list((out / f"grid_{on}" / "runs").glob("*/eval.json")))
    result["stages"].setdefault(stage, {})[on] = entry
for stage, by_device in result["stages"].items():
    if device in by_device and "cpu" in by_device and device != "cpu":
        by_device["cpu_wall_over_device_wall"] = round(by_device["cpu"]["wall_s"] / by_device[device]["wall_s"], 2)
(out / "gpu_check.json").write_text(json.dumps(result, indent=2) + "\n")
print(json.dumps(result, indent=2))
EOF
