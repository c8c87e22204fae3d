# The benchmark card's setup, read by `liayn card build` (docs/results/card.md).
# expert_return: the mean return of the demonstrations the runs imitate (the first 10
# episodes of the shipped bag, as the trainer prints it: "expert return").
# variant_seeds: the seeds asked of a second topology (its folder, e.g. node_suite), where
# they differ from seeds; variant_budgets: its env steps, where they differ from budget.
# budget: each run is read up to it. Ant and Humanoid were asked 1M and lowered to 500k
# (2026-12-25, issue 37): at 2 h per 500k on this machine, no seed of either ran 1M but
# Ant's seed 2; at 500k all three Humanoid seeds have run it.
# The baselines and ablations of issue 37, as variants (their CSVs copied by `liayn card
# import RUN --env ENV --seed K --variant NAME` from docs/results/<method>/, where their
# READMEs give the commands): nogp, SAM without the penalty, spectral norm kept
# (docs/results/nogp); purple, SAM with PURPLE at tau 6 (docs/results/purple); gail_gp and
# gail_nogp, on-policy GAIL (PPO) with and without the penalty, 3M env steps
# (docs/results/gail). bc, behaviour cloning on every env (docs/results/bc): it interacts
# with no env, so its CSV is one row at 0 env steps, the evaluation of the actor it kept
# (the lowest held-out loss), and its budget is 0.
# online_robot: `liayn robot` on a simulator free-running in real time, as a robot
# (launch_scripts/robot.sh params/sam_online_hopper.yaml; docs/robot_learning.md), 150k env
# steps = 20 minutes of the robot's time.
protocol: >
  SAM with the defaults of docs/decisions/0005 (`params/sam_wgangp_<env>.yaml` or the Hopper
  file with `env` and `demos.path` set; the files of HalfCheetah, Ant and Humanoid take
  1-step TD targets, docs/decisions/0011-0013), from the shipped bags (10 demonstrations subsampled
  by u = 20), 1 worker of batch 64 at the reduced budget of the experiments: an evaluation of
  10 episodes every 1000 iterations (2000 env steps), `threads: 1`; runs made by
  `launch_scripts/card.sh`. The paper runs 16 workers (effective batch 1024) for 10M env
  steps or 12 h. On Hopper and Walker2d the rows nogp, purple, gail gp and gail nogp are
  issue 37's baselines and ablations on the same demonstrations and evaluation: SAM without
  the penalty (spectral norm kept) and SAM with PURPLE (tau 6) to 300k, on-policy GAIL (PPO)
  with and without the penalty to 3M (evaluated every 20,480 env steps). On every env the
  row bc is behaviour cloning from the same demonstrations (no env steps: the evaluation of
  the actor it kept).
anchors:
  - "DAC (Kostrikov et al. 2019): 1M env steps."
  - "IQ-Learn (Garg et al. 2021): 500k env steps."
  - "ValueDICE (Kostrikov et al. 2020): 100k env steps."
  - "The paper: 10M env steps with 16 workers (12 h of wall clock)."
envs:
  - {env: InvertedDoublePendulum, expert_return: 9327.5, budget: 200000, seeds: 5, variant_seeds: {bc: 3}, variant_budgets: {bc: 0}}
  - {env: Hopper, expert_return: 3337.3, budget: 500000, seeds: 5, variant_seeds: {bc: 3, node_suite: 3, online_robot: 3, nogp: 3, purple: 3, gail_gp: 3, gail_nogp: 3}, variant_budgets: {bc: 0, online_robot: 150000, nogp: 300000, purple: 300000, gail_gp: 3000000, gail_nogp: 3000000}}
  - {env: Walker2d, expert_return: 4317.9, budget: 500000, seeds: 3, variant_budgets: {bc: 0, nogp: 300000, purple: 300000, gail_gp: 3000000, gail_nogp: 3000000}}
  - {env: HalfCheetah, expert_return: 9559.8, budget: 500000, seeds: 3, variant_budgets: {bc: 0}}
  - {env: AntZeroContacts, expert_return: 5166.6, budget: 500000, seeds: 3, variant_budgets: {bc: 0}}
  - {env: HumanoidZeroContacts, expert_return: 5436.3, budget: 500000, seeds: 3, variant_budgets: {bc: 0}}
