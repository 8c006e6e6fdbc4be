# CoL (2000 steps of BC pre-training of the actor on demo batches, then DDPGBC without the Q-filter) on the ten
# surgical tasks.
#
# Settings: 100k env steps, 100 demonstrations collected from each task's scripted expert, HER "future" with 4
# relabelled goals (demo batches too), a 1e5-transition buffer. Everything else is the class's default, which is the
# reference's (3x256 nets, lr 1e-3, batch 128, tau 0.005, gamma 0.99, 1000 warm-up steps, 40 gradient steps per 50 env
# steps). Observations are normalised inside the policy (running mean/std, clip 5, as the reference), so no entry uses
# rl-zoo3's `normalize` (it would normalise rewards too).
#
#   python -m rl_zoo3.train --algo col --env NeedlePick-v0            (this file is the default for --algo col)

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_demos: 100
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

# Plain Box observations, dense reward, 500-step episodes: no HER, no success flag.
ActiveTrack-v0:
  n_timesteps: !!float 1e5
  policy: MlpPolicy
  n_demos: 100
  buffer_size: 100000
  replay_buffer_class: DemoReplayBuffer
