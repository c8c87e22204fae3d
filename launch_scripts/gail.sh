#!/usr/bin/env bash
# On-policy GAIL runs of issue 37 (docs/results/gail/README.md), one after another:
#
#   launch_scripts/gail.sh ENV:PENALTY:SEED ...     # e.g. Hopper:gp:0 Walker2d:nogp:2
#
# ENV is Hopper or Walker2d (params/gail_<env>.yaml), PENALTY gp (WGAN-GP, the file's) or
# nogp (penalty.kind: none). Each run trains to 3M env steps into
# runs/ablation/gail/<env>_<penalty>_s<seed>/ (its log beside it); a run whose directory
# already holds a metrics.csv is skipped (runs do not resume: one takes minutes).
set -euo pipefail
cd "$(dirname "$0")/.."
liayn=${LIAYN:-target/release/liayn}
for job in "$@"; do
    IFS=: read -r env pen seed <<< "$job"
    short=$(tr '[:upper:]' '[:lower:]' <<< "$env")
    [[ -f params/gail_$short.yaml ]] || { echo "no params/gail_$short.yaml for $env" >&2; exit 2; }
    extra=()
    case $pen in
        gp) ;;
        nogp) extra=(-p penalty.kind:=none) ;;
        *) echo "penalty $pen: give gp or nogp" >&2; exit 2 ;;
    esac
    dir=runs/ablation/gail/${short}_${pen}_s${seed}
    if [[ -e $dir/metrics.csv ]]; then
        echo "$dir holds a run already; skipped"
        continue
    fi
    mkdir -p runs/ablation/gail
    "$liayn" train --run-dir "$dir" --no-progress --ros-args --params-file "params/gail_$short.yaml" \
        -p seed:="$seed" -p total_env_steps:=3000000 "${extra[@]}" > "$dir.log" 2>&1
    tail -n 1 "$dir.log"
done
