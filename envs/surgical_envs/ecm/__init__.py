"""The dVRK Endoscope Camera Manipulator (ECM) and what its tasks share: kinematics, the arm, the endoscope camera,
the cube scene and the task bases."""
