#!/usr/bin/env bash
# The long reproduction runs under docs/results, in slices of a wall-clock budget, resumable.
#
#   scripts/long_runs.sh [RUN ...]        # default: every run below, in this order
#   scripts/long_runs.sh --list           # the runs and their commands
#
# Each RUN is a study writing into docs/results/RUN/ with its Optuna storage (SQLite) in that
# folder, named in the command (a relative URL, so every checkout resumes the same study). A run
# goes in slices of SLICE seconds (`run --time-budget`: no trial starts after it, the ones running
# finish); after each slice the storage is checkpointed and compacted and `experiments status`'s
# summary (trials done, the worker-hours left) goes to stderr. The script never touches git: commit
# a finished run's folder yourself. The next slice starts at once, until the run finishes (exit 0:
# the tables are written and the report rendered into the same folder) or TOTAL seconds have
# passed since the script started: a slice's budget is cut to what is left of TOTAL, and no slice
# starts with under MIN_SLICE seconds left (so the script stops within TOTAL plus the trials in
# flight). Running the same script again continues: no finished trial is redone; trials a killed
# run left RUNNING are failed after their heartbeat's grace period (120 s) and done again. Every
# command names the planner settings these runs were made with (LEGACY below, recorded in each
# folder's config.json), so it continues them whatever the library's defaults become.
#
# Environment: PY (python; default python), WORKERS (local worker processes; default 2),
# SLICE (seconds per slice; default 3000, so that a slice plus one trial in flight ends within the
# hour), TOTAL (seconds for the whole script; default unlimited), MIN_SLICE (the shortest slice
# started; default 300), OUT_ROOT (default docs/results), EXTRA (extra arguments appended to every
# run command, e.g. for a tiny try-out: EXTRA="--set tune_trials=2" OUT_ROOT=/tmp/lr).
#
# Budgets: config.json of each folder states them in full.
set -euo pipefail
set -f  # no globbing: arguments such as horizons=[10,15] are passed as written
shopt -s extglob
cd "$(dirname "$0")/.."

PY=${PY:-python}
WORKERS=${WORKERS:-2}
SLICE=${SLICE:-3000}
TOTAL=${TOTAL:-0}
MIN_SLICE=${MIN_SLICE:-300}
OUT_ROOT=${OUT_ROOT:-docs/results}
EXTRA=${EXTRA:-}
START=$(date +%s)

# Tuning shared by the Ant and Humanoid gym runs and the smoothness runs (equal settings share the
# tuning studies on one storage): 100 TPE trials (20 random) per method at H=15, N=30 on one
# 200-step episode.
TUNE_AH=(--set tune_trials=100 --set startup_trials=20 --set tune_num_samples=30 --set tune_steps=200)
# The planner settings of every run below: the MPPI family repeats the last control after the shift
# (experiments.methods.LEGACY_SETTINGS; the library now defaults to zeros). No spaces: one word.
LEGACY='--set planner_settings={"MPPI":{"shift_fill":"repeat"},"LP-MPPI":{"shift_fill":"repeat"},"ColoredMPPI":{"shift_fill":"repeat"},"SMPPI":{"shift_fill":"repeat"},"SCP-MPPI":{"shift_fill":"repeat"}}'

declare -A CMD=(
  # Ant-v5: the paper's grid H {5,10,15,30} x N {10,30,100}, 10 seeds x 300-step episodes.
  [gym-ant-t100]="gym --preset paper --env Ant-v5 ${TUNE_AH[*]} --set eval_seeds=10 --set episode_steps=300"
  # Humanoid-v5: H {10,15} x N {30,100} (a Humanoid step costs 1.3x Ant's), 10 seeds x 300 steps.
  [gym-humanoid-t100]="gym --preset paper --env Humanoid-v5 ${TUNE_AH[*]} --set horizons=[10,15] --set num_samples=[30,100] --set eval_seeds=10 --set episode_steps=300"
  # Smoothness at H=15, N=100, 10 episodes x 1000 steps, tuned parameters of the gym runs above.
  [smoothness-ant-t100]="smoothness --preset paper --env Ant-v5 ${TUNE_AH[*]} --storage-of gym-ant-t100"
  [smoothness-humanoid-t100]="smoothness --preset paper --env Humanoid-v5 ${TUNE_AH[*]} --storage-of gym-humanoid-t100"
  # HalfCheetah-v5 and Hopper-v5: 100 trials (20 random) on full 1000-step episodes at H=15, N=30;
  # the paper's grid, 10 seeds x 1000 steps.
  [gym-t100]="gym --preset paper --env HalfCheetah-v5 Hopper-v5 --set tune_trials=100 --set startup_trials=20 --set tune_num_samples=30 --set eval_seeds=10"
  # Racing: 50 TPE trials per method and N (the paper's), preset tuned.
  [racing-t50]="racing --preset tuned --compile"
)
ORDER=(gym-ant-t100 gym-humanoid-t100 smoothness-ant-t100 smoothness-humanoid-t100 gym-t100 racing-t50)

storage_dir() {  # the folder holding RUN's storage
  local cmd=${CMD[$1]}
  if [[ $cmd == *"--storage-of "* ]]; then local s=${cmd##*--storage-of }; echo "$OUT_ROOT/${s%% *}"; else echo "$OUT_ROOT/$1"; fi
}

command_of() {  # the experiments arguments of RUN
  local cmd=${CMD[$1]} dir
  dir=$(storage_dir "$1")
  cmd=${cmd/--storage-of +([^ ])/}
  echo "run $cmd $LEGACY --out $OUT_ROOT/$1 --storage sqlite:///$dir/optuna.db --workers $WORKERS --no-progress $EXTRA"
}

if [[ ${1:-} == --list ]]; then
  for r in "${ORDER[@]}"; do  # as a shell would take it: the JSON quoted
    cmd=$(command_of "$r")
    echo "$r: $PY -m experiments ${cmd/"$LEGACY"/"--set '${LEGACY#--set }'"} --time-budget $SLICE"
  done
  exit 0
fi
RUNS=("$@")
[[ ${#RUNS[@]} -eq 0 ]] && RUNS=("${ORDER[@]}")
for r in "${RUNS[@]}"; do [[ -n ${CMD[$r]+x} ]] || { echo "unknown run '$r'; known: ${ORDER[*]}" >&2; exit 2; }; done

compact() {  # fold the WAL into the database file and drop free pages (a self-contained file)
  "$PY" - "$1/optuna.db" <<'EOF'
import os, sqlite3, sys
if os.path.exists(sys.argv[1]):
    con = sqlite3.connect(sys.argv[1], timeout=120)
    con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    con.execute("VACUUM")
    con.close()
EOF
}

slice_budget() {  # this slice's seconds: SLICE, cut to what is left of TOTAL; none when under MIN_SLICE
  local left
  if [[ $TOTAL == 0 ]]; then echo "$SLICE"; return 0; fi
  left=$(( TOTAL - ($(date +%s) - START) ))
  (( left >= MIN_SLICE )) || return 1
  echo $(( left < SLICE ? left : SLICE ))
}

for r in "${RUNS[@]}"; do
  while budget=$(slice_budget); do
    mkdir -p "$OUT_ROOT/$r"
    echo "[$(date -u +%FT%TZ)] $r: slice of $budget s" >&2
    set +e
    # shellcheck disable=SC2046
    "$PY" -m experiments $(command_of "$r") --time-budget "$budget"
    rc=$?
    set -e
    compact "$(storage_dir "$r")"
    if [[ $rc == 0 ]]; then
      "$PY" -m experiments report "$OUT_ROOT/$r" --out "$OUT_ROOT/$r" >/dev/null
      echo "[$(date -u +%FT%TZ)] $r: finished" >&2
      break
    elif [[ $rc == 3 ]]; then
      # progress and the worker-hours left (python -m experiments status), into the log
      "$PY" -m experiments status "$OUT_ROOT/$r" --workers "$WORKERS" 2>&1 | tail -n 4 >&2 || true
    else
      echo "[$(date -u +%FT%TZ)] $r: failed (exit $rc); fix and rerun the script" >&2
      exit "$rc"
    fi
  done
done
