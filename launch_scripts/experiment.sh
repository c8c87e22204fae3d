#!/usr/bin/env bash
# One figure of the paper, reproduced: runs its variants (seeds x settings) with `liayn
# train`, then writes the figure (PNG) and a markdown table with `liayn plot`.
#
#   launch_scripts/experiment.sh NAME [ENV] [--full] [--seeds N] [--sn all|hidden] [--only LABEL,...] [--plot-only]
#
# NAME (figure of the paper):
#   gp_vs_nogp     GP vs NoGP vs NoGP-SN vs NoGP-SN-LS (return)
#   gp_variants    WGAN-GP vs DRAGAN vs NAGARD (return and C-validity indicator)
#   lambda         gradient-penalty weight 1e-3 .. 10 (return and indicator)
#   purple         SAM vs PURPLE tau 6 vs tau 7, and tau 6 with the reference's per-batch kappa (return, G and H)
#   reward_forms   minimax vs non-saturating vs sum
#   absorbing      absorbing-state wrapping on vs off
# ENV: InvertedDoublePendulum (default) or Hopper; demonstrations from the shipped bag.
#
# --sn: where D has spectral norm, in every variant that keeps it. Without it, the
# defaults (docs/decisions/0005): the hidden layers only, as in the reference code that made
# the paper's figures. `all` is the paper's text; with it and `-p penalty.on_logit:=false`
# ||grad D|| <= 1/4 (a 1-Lipschitz logit under a sigmoid) and the C-validity indicator is 1
# whatever the penalty. Runs made before decision 0005 used `all` and the penalty on D.
#
# Budget: reduced by default so that a figure fits this machine: 1 worker (one iteration of
# Algorithm 1 per 2 env steps, batch 64), EXP_STEPS env steps per run (100k; 500k on Hopper),
# an evaluation of 10 episodes every 1000 iterations; the plot's title says so. --full runs
# the paper's (16 workers, 10M env steps, 12 h per run, evaluation every 10 iterations).
# A variant is named by its overrides, so a run shared by several figures (the base
# configuration is GP, WGAN-GP, lambda = 10 and SAM) is trained once: runs go to
# runs/exp_<env>/<overrides>_s<seed>/ and resume if present; each figure and its table to
# runs/exp_<env>/<NAME>/. --only trains just the variants named (labels as below) and
# --plot-only trains none; either way the figure shows every variant whose run exists, cut at
# this figure's budget (a shared run may have gone further for another figure).
set -euo pipefail
cd "$(dirname "$0")/.."

name=${1:-}
shift || true
env=InvertedDoublePendulum
full=false
seeds=1
only=""
plot_only=false
sn=""
while [[ $# -gt 0 ]]; do
    case $1 in
        --full) full=true ;;
        --seeds) seeds=$2; shift ;;
        --only) only=",$2,"; shift ;;
        --plot-only) plot_only=true ;;
        --sn) sn=$2; shift ;;
        InvertedDoublePendulum|Hopper) env=$1 ;;
        *) echo "unknown argument $1" >&2; exit 2 ;;
    esac
    shift
done
short=$([[ $env == Hopper ]] && echo hopper || echo idp)
base=params/sam_wgangp_$short.yaml
liayn=target/release/liayn

# Variants: label and the -p overrides that make it.
declare -a labels overrides
variant() { labels+=("$1"); overrides+=("$2"); }
case $name in
    gp_vs_nogp)
        variant GP ""
        variant NoGP "-p penalty.kind:=none"
        variant NoGP-SN "-p penalty.kind:=none -p discriminator.spectral_norm:=off"
        variant NoGP-SN-LS "-p penalty.kind:=none -p discriminator.spectral_norm:=off -p discriminator.label_smoothing:=true" ;;
    gp_variants)
        variant WGAN-GP ""
        variant DRAGAN "-p penalty.kind:=dragan"
        variant NAGARD "-p penalty.kind:=nagard" ;;
    lambda)
        for l in 0.001 0.01 0.1 1.0; do variant "lambda=$l" "-p penalty.lambda:=$l"; done
        variant "lambda=10" "" ;;
    purple)
        variant SAM ""
        variant "PURPLE-tau6" "-p purple.enabled:=true -p purple.tau:=6.0"
        variant "PURPLE-tau7" "-p purple.enabled:=true -p purple.tau:=7.0"
        # The reference's kappa: one per batch, sigma_on over a window of 10 batch means.
        variant "PURPLE-tau6-batch" "-p purple.enabled:=true -p purple.tau:=6.0 -p purple.kappa:=per_batch" ;;
    reward_forms)
        variant minimax ""
        for f in non_saturating sum; do variant "$f" "-p reward.form:=$f"; done ;;
    absorbing)
        variant absorbing ""
        variant no-absorbing "-p absorbing:=false" ;;
    *)
        sed -n '2,/^set -euo/p' "$0" | sed '$d' >&2
        exit 2 ;;
esac
case $sn in
    "") sn_text="" ;;
    all|hidden)
        sn_text=", spectral norm on $sn layers"
        for i in "${!overrides[@]}"; do
            # A variant without spectral norm stays without.
            [[ ${overrides[$i]} == *spectral_norm* ]] || overrides[$i]="-p discriminator.spectral_norm:=$sn${overrides[$i]:+ ${overrides[$i]}}"
        done ;;
    *) echo "--sn is all or hidden, not $sn" >&2; exit 2 ;;
esac

if $full; then
    steps=10000000
    budget=(-p workers:=16 -p total_env_steps:=$steps)
    budget_text="paper budget: 16 workers, 10M env steps"
else
    default_steps=$([[ $env == Hopper ]] && echo 500000 || echo 100000)
    steps=${EXP_STEPS:-$default_steps}   # EXP_STEPS: another budget (a smoke run: a few thousand)
    every=${EXP_EVAL_EVERY:-1000}        # iterations between evaluations
    budget=(-p workers:=1 -p "total_env_steps:=$steps" -p wall_clock_hours:=0.0
            -p "eval.every:=$every" -p eval.episodes:=10 -p checkpoint.every_env_steps:=25000)
    budget_text="reduced budget: 1 worker, $([[ $steps -ge 1000 ]] && echo "$((steps / 1000))k" || echo "$steps") env steps"
fi
root=${EXP_ROOT:-runs}/exp_$short   # EXP_ROOT: another folder for the runs
out=$root/$name
mkdir -p "$out"
# The run directory of a variant: its overrides as a name ("base" for none).
slug() {
    local s=${1//-p /}
    s=${s//:=/=}
    s=${s// /,}
    echo "${s:-base}"
}
plots=()
missing=()
failed=()
for i in "${!labels[@]}"; do
    label=${labels[$i]}
    train=true
    if $plot_only || [[ -n $only && $only != *",$label,"* ]]; then train=false; fi
    for ((seed = 0; seed < seeds; seed++)); do
        dir=$root/$(slug "${overrides[$i]}")_s$seed
        if ! $train; then
            :
        elif [[ -f $dir/checkpoints/latest ]]; then
            echo "== $label seed $seed: resuming $dir"
            "$liayn" train --resume "$dir" --total-env-steps "$steps" --no-progress || failed+=("$label seed $seed")
        else
            echo "== $label seed $seed: $dir"
            # A run that fails (its error is in the output above) does not stop the others.
            # shellcheck disable=SC2086 # the overrides are words
            "$liayn" train --run-dir "$dir" --no-progress --ros-args --params-file "$base" \
                -p "env:=$env" -p "seed:=$seed" "${budget[@]}" ${overrides[$i]} || failed+=("$label seed $seed")
        fi
        if [[ -f $dir/metrics.csv ]]; then
            plots+=("$dir:$label")
        else
            missing+=("$label seed $seed")
        fi
    done
done
if [[ ${#plots[@]} -eq 0 ]]; then
    echo "no run of $name exists yet under $root" >&2
    exit 1
fi

# "a, b, c" of the arguments.
listed() {
    local IFS=,
    echo "$*" | sed 's/,/, /g'
}
title="$env, $name ($budget_text$sn_text)"
{
    echo "# $title"
    echo
    if [[ ${#missing[@]} -gt 0 ]]; then
        echo "Not run yet: $(listed "${missing[@]}")."
        echo
    fi
    if [[ ${#failed[@]} -gt 0 ]]; then
        echo "Failed (drawn up to where they stopped): $(listed "${failed[@]}")."
        echo
    fi
    echo "## evaluation return"
    "$liayn" plot --until "$steps" -o "$out/return.png" --title "$title: return" "${plots[@]}"
    echo
    echo "## C-validity indicator"
    "$liayn" plot --until "$steps" -o "$out/c_validity.png" --title "$title: C-validity" --y eval_c_validity --spread "" "${plots[@]}"
    if [[ $name == purple ]]; then
        for col in eval_g_mean eval_h_mean; do
            echo
            echo "## $col"
            "$liayn" plot --until "$steps" -o "$out/$col.png" --title "$title: $col" --y "$col" --spread "" "${plots[@]}"
        done
    fi
} | tee "$out/table.md"
echo "figures and table in $out"
[[ ${#failed[@]} -eq 0 ]] || { echo "failed: ${failed[*]}" >&2; exit 1; }
