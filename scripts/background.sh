#!/usr/bin/env bash
# The background work of issue 14 for one session of MINUTES, in one command, on 2 cores:
#
#   nohup scripts/background.sh [MINUTES] > background.log 2>&1 &     # default 130 minutes
#
# core 1: Humanoid-v5 TQC training towards the zoo's 2M steps (reached on 2026-12-21, as was
#         Ant TD3's 1M, the last job: every agent is trained, so a run now only reports that),
#         resumed, stopped cleanly at MINUTES;
# core 2: the unfinished long runs (scripts/long_runs.sh, 1 worker, TOTAL = MINUTES), and with the
#         time left once they finish, the cross-check agents: Humanoid-v5 PPO towards the zoo's
#         10M steps, then a second Ant-v5 SAC run (seed 1, the zoo's 1M steps, reached on
#         2026-12-20: the seed-0 run was refilled three times and evaluates at 1184 against the
#         zoo's 4616), then Ant-v5 TD3 towards its 1M (each skipped once trained).
# Once TQC is trained, core 1 takes cross-check agents too (each agent is claimed by one core).
# Each job resumes where the last session stopped and saves on its wall-clock cap (training also
# every CHECKPOINT_MINUTES, default 40: a Humanoid replay buffer checkpoint takes about a minute).
# With COMMIT=1 (default) the long runs commit their folders after each slice, and each training
# job, when it stops, commits its policy folder with the README's policies table and evaluation
# history and the learning-curve figure regenerated (`python -m spectral.policies table --readme
# README.md` and `... curves --figure FIGURE --readme README.md`, from the committed policy folders
# and its own, one job at a time). Logs: LOG_DIR (default
# /tmp/torch-lpmppi-logs): tqc.log, long_runs.log, ppo-Humanoid-v5.log, sac-Ant-v5.log, td3-Ant-v5.log.
#
# Environment: PY (default .venv/bin/python), COMMIT (1), CHECKPOINT_MINUTES (40), LOG_DIR, RUNS
# (the long runs, default gym-t100), SLICE (2400 s per long-run slice), POLICIES (the policy
# folders' root, default spectral/policies), FIGURE (the learning curves, default
# docs/figures/policies.png).
set -euo pipefail
cd "$(dirname "$0")/.."

MINUTES=${1:-130}
if ! [[ $MINUTES =~ ^[0-9]+$ ]] || (( MINUTES < 1 )); then
  echo "MINUTES must be a whole number of minutes >= 1, got '$MINUTES'" >&2
  exit 2
fi
PY=${PY:-.venv/bin/python}
COMMIT=${COMMIT:-1}
CHECKPOINT_MINUTES=${CHECKPOINT_MINUTES:-40}
LOG_DIR=${LOG_DIR:-/tmp/torch-lpmppi-logs}
RUNS=${RUNS:-gym-t100}
SLICE=${SLICE:-2400}
POLICIES=${POLICIES:-spectral/policies}
FIGURE=${FIGURE:-docs/figures/policies.png}
END=$(( $(date +%s) + MINUTES * 60 ))
mkdir -p "$LOG_DIR"
CLAIMS="$LOG_DIR/claims.$$"  # one empty folder per cross-check agent a core has taken (mkdir is atomic)
mkdir -p "$CLAIMS"
trap 'rm -rf "$CLAIMS"' EXIT

log() { echo "[$(date -u +%FT%TZ)] $*" >&2; }

commit() {  # MESSAGE PATH...: git commit, retried while another commit (the long runs') holds the index
  local msg=$1; shift
  for _ in 1 2 3 4 5 6; do
    git commit -q -m "$msg" -- "$@" >/dev/null 2>&1 && return 0
    git diff --quiet HEAD -- "$@" && return 0  # nothing to commit
    sleep 5
  done
  log "could not commit $*"
}

train() {  # ALGO ENV OUT MINUTES [SEED]: resume the policy in OUT for MINUTES, then commit it
  local algo=$1 env=$2 out=$3 minutes=$4 seed=${5:-0}
  log "train $algo $env (seed $seed): $minutes min -> $out"
  "$PY" -m spectral.train --algo "$algo" --env "$env" --seed "$seed" --resume --max-minutes "$minutes" \
    --checkpoint-minutes "$CHECKPOINT_MINUTES" --no-progress --out "$out" || { log "train $algo $env failed"; return 1; }
  [[ $COMMIT == 1 ]] || return 0
  (  # one job at a time: the tables are made from what is committed, so they match the commit
    flock 9
    policies_readme "$out"
    git add -- "$out" README.md "$FIGURE"
    commit "spectral: $algo $env at the end of a session (scripts/background.sh)" "$out" README.md "$FIGURE"
  ) 9> "$LOG_DIR/commit.lock"
}

policies_readme() {  # OUT: README's policies table and history, and FIGURE, from the committed policy folders, OUT as it is now
  local out=$1 tmp                  # (not from the working tree: another job's folder may hold an
  tmp=$(mktemp -d)                  # uncommitted checkpoint)
  git archive HEAD "$POLICIES" | tar -x -C "$tmp"
  rm -rf "${tmp:?}/$out" && mkdir -p "$tmp/$out" && cp -r "$out/." "$tmp/$out/"
  "$PY" -m spectral.policies table "$tmp/$POLICIES" --readme README.md >&2
  "$PY" -m spectral.policies curves "$tmp/$POLICIES" --figure "$FIGURE" --readme README.md >&2
  rm -rf "$tmp"
}

trained() {  # JSON: whether the policy's <env>.json says it reached its requested steps
  [[ -f $1 ]] && "$PY" -c 'import json, sys; m = json.load(open(sys.argv[1])); sys.exit(0 if m["steps"] >= m["steps_requested"] else 1)' "$1"
}

unfinished=()  # the long runs not finished yet (a finished one is not run again)
for r in $RUNS; do
  if [[ -f docs/results/$r/config.json ]] && "$PY" -m experiments status "docs/results/$r" --json 2>/dev/null \
      | "$PY" -c 'import json, sys; sys.exit(0 if json.load(sys.stdin)["finished"] else 1)'; then
    log "$r: finished, not run again"
  else
    unfinished+=("$r")
  fi
done

cross_checks() {  # the cross-check agents in order, each trained (until finished or the time is up) by the first core to claim it
  local job algo env out seed left
  for job in "ppo Humanoid-v5 Humanoid-v5-ppo 0" "sac Ant-v5 Ant-v5-sac-seed1 1" "td3 Ant-v5 Ant-v5-td3 0"; do
    read -r algo env out seed <<< "$job"
    out=$POLICIES/$out
    if trained "$out/$env.json"; then log "$algo $env: trained to the zoo's steps, not run again"; continue; fi
    mkdir "$CLAIMS/$algo-$env-$seed" 2>/dev/null || { log "$algo $env: taken by the other core"; continue; }
    left=$(( (END - $(date +%s)) / 60 ))
    if (( left < 10 )); then log "no time left for $algo $env ($left min)"; break; fi
    train "$algo" "$env" "$out" "$left" "$seed" > "$LOG_DIR/$algo-$env.log" 2>&1 || true  # failure logged; next agent
  done
}

(
  if trained "$POLICIES/Humanoid-v5-tqc/Humanoid-v5.json"; then
    log "tqc Humanoid-v5: trained to the zoo's steps; core 1 takes cross-check agents"
    cross_checks
  else
    train tqc Humanoid-v5 "$POLICIES/Humanoid-v5-tqc" "$MINUTES" > "$LOG_DIR/tqc.log" 2>&1
  fi
) &
tqc=$!

(
  if (( ${#unfinished[@]} )); then
    COMMIT=$COMMIT PY=$PY WORKERS=1 SLICE=$SLICE MIN_SLICE=60 TOTAL=$(( MINUTES * 60 )) \
      scripts/long_runs.sh "${unfinished[@]}" > "$LOG_DIR/long_runs.log" 2>&1 || log "long runs stopped with exit $?"
  fi
  cross_checks  # then the cross-check agents
) &
second=$!

status=0
wait "$tqc" || status=1
wait "$second" || status=1
log "done"
exit "$status"
