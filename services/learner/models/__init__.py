"""The networks and what they read: the state estimator, PRIOR's actor, the teacher and the critic,
the observation histories, the observation layout and the robot's mirror on tensors."""
