"""The robot model: MDH parameters, conventions, kinematics, joint terms, priors, IK."""
