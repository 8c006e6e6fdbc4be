"""The ten tasks, one module each, under SurRoL's module names."""
