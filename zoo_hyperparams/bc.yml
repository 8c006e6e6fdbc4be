# BC (a 3x256 actor fitted to the demonstrations) on the ten surgical tasks. It never acts in the env while learning:
# n_timesteps counts its gradient steps.
#
# Settings: 100k gradient steps on 100 demonstrations collected from each task's scripted expert. Everything else is
# the class's default. Observations are normalised inside the policy (statistics of the demo states), so no entry uses
# rl-zoo3's `normalize`.
#
#   python -m rl_zoo3.train --algo bc --env NeedlePick-v0            (this file is the default for --algo bc)

ECMReach-v0: &goal-task
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_demos: 100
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
