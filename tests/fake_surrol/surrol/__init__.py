"""A small stand-in for the SurRoL package, for tests: SurRoL's API shape without its physics.

What it reproduces: the module and class names of the ten tasks, the old gym API (``reset() -> obs``,
``step() -> (obs, reward, done, info)``, ``seed()``, ``render(mode)``), old-gym-style spaces, goal-dict
observations with SurRoL's sizes, a vectorised ``compute_reward``, ``get_oracle_action``, sampling from numpy's
global RNG, ``np.float`` in StaticTrack and ActiveTrack, and one world shared by every instance of a process
(:mod:`surrol.world`, standing in for PyBullet's implicit default client).
"""
