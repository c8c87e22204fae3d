#!/usr/bin/env bash
# The benchmark card (docs/results/card.md): its runs, and the card rebuilt from their CSVs.
#
#   launch_scripts/card.sh run ENV SEED [--suite] [-p key:=value ...]   # train, or resume, one run
#   launch_scripts/card.sh import                                        # every run's CSV into docs/results/card/
#   launch_scripts/card.sh build                                         # docs/results/card.md from the CSVs
#
# A run trains SAM with the default configuration (the env's params/sam_wgangp_<env>.yaml, else
# the Hopper file) on ENV (InvertedDoublePendulum, Hopper,
# Walker2d, HalfCheetah, AntZeroContacts, HumanoidZeroContacts: the bags of the Ant and
# Humanoid experts hold those variants, docs/decisions/0009) from its shipped bag, 1 worker, the budget of
# docs/results/card/card.yaml, an evaluation of 10 episodes every 1000 iterations, a
# checkpoint every 20k env steps, into runs/card/<ENV>/seed<SEED> (--suite: the node suite
# composed on the in-process bus, `liayn graph --in-process`, into runs/card/<ENV>/node_suite/seed<SEED>).
# Run it again to resume a run where its last checkpoint left it, on to the budget of
# card.yaml as it is now (a run made under a smaller budget goes on). Ctrl-C (SIGINT) stops
# it with a checkpoint. Each run has a ROS_DOMAIN_ID of its own (its diagnostics topics),
# 30 + a number from ENV and SEED, unless ROS_DOMAIN_ID is set.
# `-p` values after ENV SEED are extra overrides of a fresh run (an ablation; give such a run
# another folder with CARD_RUNS=runs/ablation/NAME). On a resume only `-p total_env_steps:=N`
# counts: the ablation's budget in place of card.yaml's.
set -euo pipefail
cd "$(dirname "$0")/.."
liayn=${LIAYN:-target/release/liayn}
runs=${CARD_RUNS:-runs/card}

budget_of() {
    grep -E "env: $1," docs/results/card/card.yaml | sed -E 's/.*budget: ([0-9]+).*/\1/'
}
# The short name of the env's files: params/sam_wgangp_<short>.yaml, bags/<short>_expert
# (the zero-contact variants share their base env's; expert::short_name in Rust).
short_of() {
    case ${1%ZeroContacts} in
        InvertedDoublePendulum) echo idp ;;
        Hopper | Walker2d | HalfCheetah | Ant | Humanoid) tr '[:upper:]' '[:lower:]' <<< "${1%ZeroContacts}" ;;
        *) echo "unknown env $1" >&2; exit 2 ;;
    esac
}

cmd=${1:-}
shift || true
case $cmd in
run)
    env=${1:?ENV}; seed=${2:?SEED}; shift 2
    suite=false
    extra=()
    while [[ $# -gt 0 ]]; do
        case $1 in
            --suite) suite=true ;;
            -p) extra+=(-p "$2"); shift ;;
            *) echo "unknown argument $1" >&2; exit 2 ;;
        esac
        shift
    done
    budget=$(budget_of "$env")
    [[ -n $budget ]] || { echo "no budget for $env in docs/results/card/card.yaml" >&2; exit 2; }
    envs=(InvertedDoublePendulum Hopper Walker2d HalfCheetah Ant Humanoid)
    # A zero-contact variant takes its base env's domain (the card runs one or the other).
    for i in "${!envs[@]}"; do [[ ${envs[$i]} == "${env%ZeroContacts}" ]] && e=$i; done
    offset=0; $suite && offset=5
    export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((30 + 10 * e + seed + offset))}
    # The env's own SAM file where it has one (HalfCheetah, Ant and Humanoid: 1-step targets,
    # decisions 0011-0013), else the Hopper file, the paper's configuration, with env and bag set.
    short=$(short_of "$env")
    params_file=params/sam_wgangp_$short.yaml
    [[ -f $params_file ]] || params_file=params/sam_wgangp_hopper.yaml
    params=(--ros-args --params-file "$params_file" -p env:="$env"
        -p demos.path:=bags/"$short"_expert -p seed:="$seed" -p workers:=1 -p threads:=1
        -p total_env_steps:="$budget" -p wall_clock_hours:=0.0 -p eval.every:=1000
        -p eval.episodes:=10 -p checkpoint.every_env_steps:=20000 "${extra[@]}")
    if $suite; then
        dir=$runs/$env/node_suite/seed$seed
        if [[ -e $dir/checkpoints/latest ]]; then
            exec $liayn graph --in-process --resume --run-dir "$dir"
        fi
        mkdir -p "$(dirname "$dir")"
        exec $liayn graph --in-process --workers 1 --run-dir "$dir" "${params[@]}"
    fi
    dir=$runs/$env/seed$seed
    if [[ -e $dir/checkpoints/latest ]]; then
        # An ablation's own budget (-p total_env_steps:=N among the overrides) holds on resume.
        for x in "${extra[@]}"; do [[ $x == total_env_steps:=* ]] && budget=${x#total_env_steps:=}; done
        exec $liayn train --resume "$dir" --total-env-steps "$budget" --no-progress
    fi
    mkdir -p "$(dirname "$dir")"
    exec $liayn train --run-dir "$dir" --no-progress "${params[@]}"
    ;;
import)
    shopt -s nullglob
    for d in "$runs"/*/seed* "$runs"/*/node_suite/seed*; do
        rel=${d#"$runs"/}
        env=${rel%%/*}
        seed=${d##*/seed}
        variant=()
        [[ $rel == */node_suite/* ]] && variant=(--variant node_suite)
        if [[ ! -e $d/metrics.csv && ! -e $d/eval.csv ]]; then
            echo "skipping $d: no evaluation yet" >&2
            continue
        fi
        $liayn card import "$d" --env "$env" --seed "$seed" "${variant[@]}"
    done
    ;;
build)
    # Every seed's curve per env, then the card.
    shopt -s nullglob
    for d in docs/results/card/*/; do
        env=$(basename "$d")
        csvs=("$d"seed*.csv)
        [[ ${#csvs[@]} -gt 0 ]] || continue
        series=()
        for c in "${csvs[@]}"; do s=${c##*/seed}; series+=("$c:seed ${s%.csv}"); done
        budget=$(budget_of "$env")  # the curves end where the card stops reading the runs
        $liayn plot -o "docs/results/card/$env.png" --spread "" ${budget:+--until "$budget"} \
            --title "$env: SAM, every seed (card protocol)" "${series[@]}" > /dev/null
    done
    $liayn card build
    ;;
*)
    sed -n 2,20p "$0" >&2
    exit 2
    ;;
esac
