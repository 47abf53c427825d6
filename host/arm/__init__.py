"""The host's model of the arm it drives: kinematics, dynamics and the reference trajectories."""
