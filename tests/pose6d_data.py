
import numpy as np

from optcal.files.measurements import make_measurements
from optcal.model.joint_terms import effective_joints
from optcal.model.kinematics import model_for
from optcal.model.transforms import euler_xyz_matrix
from optcal.simulate import ErrorPreset, perturb_robot, random_configurations


def sim6d(nominal, seed=3, poses=60, noise=0.0, rot_noise_deg=0.0):
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    q = random_configurations(truth, poses, rng)
    T = model_for(truth).pose(effective_joints(truth, q), truth.parameters())
    p = model_for(truth).position(effective_joints(truth, q), truth.parameters())
    W = euler_xyz_matrix(np.radians([20.0, -70.0, 150.0]))
    Rg = euler_xyz_matrix(np.radians([5.0, 10.0, -100.0]))
    tg = np.array([2000.0, -500.0, 300.0])
    a = (p - tg) @ Rg + noise * rng.normal(size=p.shape)
    Rm = np.einsum("ji,njk,kl->nil", Rg, T[:, :3, :3], W)
    if rot_noise_deg:
        Rm = Rm @ euler_xyz_matrix(np.radians(rot_noise_deg) * rng.normal(size=(poses, 3)))
    meas = make_measurements(q, placement="T", point=a, rotation=Rm, robot=nominal)
    return truth, meas, W


def sim6d_setups(nominal, seed=5, poses=30, noise=0.0):
    """Two instrument set-ups ("S1", "S2", other poses of the tracker) of one target fixed
    on the flange: (truth, measurements, the target's rotation relative to the flange)."""
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    q = random_configurations(truth, 2 * poses, rng)
    T = model_for(truth).pose(effective_joints(truth, q), truth.parameters())
    p = model_for(truth).position(effective_joints(truth, q), truth.parameters())
    W = euler_xyz_matrix(np.radians([20.0, -70.0, 150.0]))
    frames = [(euler_xyz_matrix(np.radians([5.0, 10.0, -100.0])), np.array([2000.0, -500, 300])),
              (euler_xyz_matrix(np.radians([-3.0, 4.0, 60.0])), np.array([-800.0, 1500, 0]))]
    a, Rm = np.zeros_like(p), np.zeros_like(T[:, :3, :3])
    for k, (Rg, tg) in enumerate(frames):
        s = slice(k * poses, (k + 1) * poses)
        a[s] = (p[s] - tg) @ Rg + noise * rng.normal(size=p[s].shape)
        Rm[s] = np.einsum("ji,njk,kl->nil", Rg, T[s, :3, :3], W)
    placement = np.repeat(["S1", "S2"], poses)
    meas = make_measurements(q, placement=placement, point=a, rotation=Rm, robot=nominal)
    return truth, meas, W
