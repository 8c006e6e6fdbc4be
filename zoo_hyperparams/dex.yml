# DEX (Huang et al., ICRA 2023) on the ten surgical tasks, with the paper's settings: 100k steps, 100 demonstrations
# collected from each task's scripted expert, guidance weight alpha 5, k 5 nearest neighbours, HER "future" with 4
# relabelled goals, and the paper's 1e5-transition replay buffer. Everything else is DEX's default, which is the
# paper's (3x256 ReLU nets, one critic, lr 1e-3, batch 128, tau 0.005, gamma 0.99, Gaussian noise 0.1,
# 1000 warm-up steps, 40 gradient steps per 50 env steps). Observations are normalised inside the policy, so no entry
# uses rl-zoo3's `normalize` (it would normalise rewards too).
#
#   python -m rl_zoo3.train --algo dex --env NeedlePick-v0            (this file is the default for --algo dex)

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_demos: 100
  alpha: 5.0
  k: 5
  buffer_size: 100000
  replay_buffer_class: DemoHerReplayBuffer
  replay_buffer_kwargs: "dict(n_sampled_goal=4, goal_selection_strategy='future')"
  monitor_kwargs: "dict(info_keywords=('is_success',))"

MisOrient-v0:
  <<: *goal-task

StaticTrack-v0:
  <<: *goal-task

NeedleReach-v0:
  <<: *goal-task

GauzeRetrieve-v0:
  <<: *goal-task

NeedlePick-v0:
  <<: *goal-task

PegTransfer-v0:
  <<: *goal-task

NeedleRegrasp-v0:
  <<: *goal-task

BiPegTransfer-v0:
  <<: *goal-task

# A plain Box observation with a dense reward and 500-step episodes: no goals to relabel and no success flag.
ActiveTrack-v0:
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_demos: 100
  alpha: 5.0
  k: 5
  buffer_size: 100000
  replay_buffer_class: DemoReplayBuffer
