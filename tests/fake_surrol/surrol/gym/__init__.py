"""SurRoL's gym layer (old gym API); the old ``gym`` package itself is emulated by :mod:`surrol.gym.spaces`."""
