# sb3-dex's normalised DDPG + HER, the reference's DDPG (action penalty mean(a^2), critic target clipped to [-100,
# 0]), no demonstrations, on the ten surgical tasks. SB3's own DDPG is `--algo ddpg` (zoo_hyperparams/ddpg.yml).
#
# Settings: 100k env steps, HER "future" with 4 relabelled goals, a 1e5-transition buffer. Everything else is the
# class's default, which is the reference's (3x256 nets, lr 1e-3, Gaussian noise 0.1, batch 128, tau 0.005, gamma
# 0.99, 1000 warm-up steps, 40 gradient steps per 50 env steps). Observations are normalised inside the policy
# (running mean/std, clip 5, as the reference), so no entry uses rl-zoo3's `normalize` (it would normalise rewards
# too).
#
#   python -m rl_zoo3.train --algo ddpg_norm --env NeedlePick-v0            (this file is the default for --algo ddpg_norm)

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  buffer_size: 100000
  replay_buffer_class: HerReplayBuffer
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
  buffer_size: 100000
