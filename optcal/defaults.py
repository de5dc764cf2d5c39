"""The defaults that several layers share, stated once: the noise a simulation, a plan's
prediction and a study assume, and the predictor's sample of the workspace."""

SEAT_NOISE_MM = 0.01  # 1-sigma seating noise of a touch, mm per axis
JOINT_NOISE = 0.002  # 1-sigma joint reading noise, deg (revolute) or mm (prismatic)
POINT_NOISE_MM = 0.02  # 1-sigma noise of an instrument point, mm per axis
ORIENTATION_NOISE_DEG = 0.01  # 1-sigma per axis of a measured orientation (a 6D probe's)
WORKSPACE_SAMPLES = 400  # random configurations the workspace is represented by
WORKSPACE_SEED = 2026  # their seed (the same sample for every plan and study)
