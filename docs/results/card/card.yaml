# The benchmark card's setup, read by `liayn card build` (docs/results/card.md).
# expert_return: the mean return of the demonstrations the runs imitate (the first 10
# episodes of the shipped bag, as the trainer prints it: "expert return").
# variant_seeds: the seeds asked of a second topology (its folder, e.g. node_suite), where
# they differ from seeds; variant_budgets: its env steps, where they differ from budget.
# budget: each run is read up to it. Ant and Humanoid were asked 1M and lowered to 500k
# (2026-12-25, issue 37): at 2 h per 500k on this machine, no seed of either ran 1M but
# Ant's seed 2; at 500k all three Humanoid seeds have run it.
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
  steps or 12 h.
anchors:
  - "DAC (Kostrikov et al. 2019): 1M env steps."
  - "IQ-Learn (Garg et al. 2021): 500k env steps."
  - "ValueDICE (Kostrikov et al. 2020): 100k env steps."
  - "The paper: 10M env steps with 16 workers (12 h of wall clock)."
envs:
  - {env: InvertedDoublePendulum, expert_return: 9327.5, budget: 200000, seeds: 5}
  - {env: Hopper, expert_return: 3337.3, budget: 500000, seeds: 5, variant_seeds: {node_suite: 3, online_robot: 3}, variant_budgets: {online_robot: 150000}}
  - {env: Walker2d, expert_return: 4317.9, budget: 500000, seeds: 3}
  - {env: HalfCheetah, expert_return: 9559.8, budget: 500000, seeds: 3}
  - {env: AntZeroContacts, expert_return: 5166.6, budget: 500000, seeds: 3}
  - {env: HumanoidZeroContacts, expert_return: 5436.3, budget: 500000, seeds: 3}
