"""The dVRK Endoscope Camera Manipulator (ECM) and what its tasks share: kinematics, the arm, the endoscope camera,
the robot, the cube scene, the tracking component and the env."""
