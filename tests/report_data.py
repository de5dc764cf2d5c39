"""Realistic inputs for the report tests, computed from simulations (not hand-typed numbers).

``identify_result`` builds an identification result dict (the schema of ``optcal identify
--json``) from a simulated experiment: a true robot, touches with noise and one outlier, a
"calibrated" model close to the truth, and every figure (residuals, hole spacing, singular
values, standard deviations, error against the truth) computed with numpy from them.
``plan_result`` builds a plan dict (the schema of ``planning``'s ``PlanResult.to_dict()``)
from reachable touches of the nominal robot and observability indices of the plan and of
random plans.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from optcal.model.kinematics import model_for, sphere_positions, stylus_directions
from optcal.model.params import layout_for
from optcal.model.robot import Joint, JointType, Robot
from optcal.simulate import (
    ErrorPreset,
    perturb_robot,
    random_configurations,
    simulate_touches,
    tilt_of,
)


def seven_axis_robot() -> Robot:
    """A 7R arm like a KUKA LBR iiwa, in modified DH (44 parameters with tool and base)."""
    rows = [(0, 340), (-90, 0), (90, 400), (90, 0), (-90, 400), (-90, 0), (90, 126)]
    limits = [170, 120, 170, 120, 170, 120, 175]
    joints = tuple(Joint(name=f"a{i + 1}", type=JointType.REVOLUTE, alpha=math.radians(al),
                         a=0.0, theta=0.0, d=float(d), beta=0.0, beta_declared=False,
                         limits=(-math.radians(lim), math.radians(lim)))
                   for i, ((al, d), lim) in enumerate(zip(rows, limits, strict=True)))
    # mounted 400 mm below the plate's table, so that both placements are comfortable
    return Robot(name="iiwa-like-7r", joints=joints, tool_xyz=(0.0, 0.0, 100.0),
                 base_xyz=(0.0, 0.0, -400.0))


def _groups(placement, hole):
    seen: dict = {}
    for k, key in enumerate(zip(placement, hole, strict=True)):
        seen.setdefault(key, []).append(k)
    return [(pl, h, np.array(idx)) for (pl, h), idx in seen.items()]


def _rigid_error(source, target):
    """Residuals (N,) of the best rigid alignment of source onto target (Kabsch)."""
    cs, ct = source.mean(0), target.mean(0)
    U, _, Vt = np.linalg.svd((source - cs).T @ (target - ct))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    R = Vt.T @ S @ U.T
    return np.linalg.norm((source - cs) @ R.T + ct - target, axis=1)


def _indices(sv: np.ndarray, count: int) -> dict:
    sv = np.asarray(sv, dtype=float)
    return {"O1": float(np.exp(np.mean(np.log(sv))) / math.sqrt(count)),
            "O2": float(sv.min() / sv.max()), "O3": float(sv.min()),
            "O4": float(sv.min() ** 2 / sv.max()), "O5": float(1.0 / np.sum(1.0 / sv))}


def _scatter_jacobian(robot, q, groups, reach):
    """Stacked d(residual)/d(p) with each hole's point eliminated, columns scaled to mm."""
    layout = layout_for(robot.n_joints)
    J = model_for(robot).jacobian_p(q, robot.parameters())
    blocks = [(J[idx] - J[idx].mean(axis=0)).reshape(-1, J.shape[2]) for _, _, idx in groups]
    scales = np.where(layout.is_angle(), reach, 1.0)
    return np.concatenate(blocks) * scales, scales


def identify_result(nominal: Robot, plate, seed: int = 0, with_truth: bool = True,
                    outlier: bool = True) -> dict:
    rng = np.random.default_rng(seed)
    truth = perturb_robot(nominal, rng, ErrorPreset.INDUSTRIAL)
    exp = simulate_touches(truth, plate, rng, touches=5)
    q = exp.q_recorded.copy()
    if outlier:
        q[8, 1] += math.radians(0.5)  # a misread touch
    groups = _groups(exp.placement, exp.hole)
    layout = layout_for(nominal.n_joints)
    reach = float(np.linalg.norm(sphere_positions(nominal, q), axis=1).max())

    # identifiability: pivoted QR of the scaled scatter Jacobian picks the identified set
    import scipy.linalg

    Js, scales = _scatter_jacobian(nominal, q, groups, reach)
    sv = np.linalg.svd(Js, compute_uv=False)
    tol = 1e-8
    rank = int(np.sum(sv > tol * sv[0]))
    base = np.array([n.startswith("base_") for n in layout.names])
    # without a prismatic joint nothing fixes the overall scale: keep the longest length
    scale_fixed = np.zeros(len(layout), dtype=bool)
    if not nominal.has_prismatic:
        lengths = np.array([(n[0] in "ad" and n[1:].isdigit()) for n in layout.names])
        scale_fixed[np.argmax(np.where(lengths, np.abs(nominal.parameters()), -1.0))] = True
    Jc = Js.copy()
    Jc[:, base | scale_fixed] = 0.0
    _, R, piv = scipy.linalg.qr(Jc, pivoting=True, mode="economic")
    keep = np.abs(np.diag(R)) > tol * abs(R[0, 0])
    free = np.sort(piv[:int(keep.sum())])

    def scatter(p, rows):
        pos = model_for(nominal).position(q[rows], p)
        out = []
        for _, _, idx in groups:
            sel = idx[np.isin(idx, rows)]
            loc = np.searchsorted(rows, sel)
            out.append((pos[loc] - pos[loc].mean(axis=0)).ravel())
        return np.concatenate(out)

    def gauss_newton(rows):
        p = nominal.parameters()
        for _ in range(8):
            J = model_for(nominal).jacobian_p(q[rows], p)
            blocks = []
            for _, _, idx in groups:
                loc = np.searchsorted(rows, idx[np.isin(idx, rows)])
                blocks.append((J[loc] - J[loc].mean(axis=0)).reshape(-1, J.shape[2]))
            Jf = np.concatenate(blocks)[:, free] * scales[free]
            step = np.linalg.lstsq(Jf, -scatter(p, rows), rcond=None)[0]
            p = p.copy()
            p[free] += step * scales[free]
        return p

    # a real fit: Gauss-Newton on the identified set; touches far off are flagged as
    # outliers and the fit repeated without them (residuals about the used touches' mean)
    all_rows = np.arange(len(q))
    p_nom = nominal.parameters()
    used = np.ones(len(q), dtype=bool)

    def residuals(robot, used):
        pos = sphere_positions(robot, q)
        out = np.zeros(len(q))
        for _, _, idx in groups:
            centre = pos[idx[used[idx]]].mean(axis=0)
            out[idx] = np.linalg.norm(pos[idx] - centre, axis=1)
        return out, pos

    for _ in range(4):
        p_cal = gauss_newton(all_rows[used])
        calibrated = nominal.with_parameters(p_cal)
        after, _ = residuals(calibrated, used)
        worst = np.argsort(after)[::-1][:max(1, len(q) // 20)]  # at most 5 % flagged
        new_used = np.ones(len(q), dtype=bool)
        new_used[worst[after[worst] > max(5.0 * np.median(after), 0.05)]] = False
        if np.array_equal(new_used, used):
            break
        used = new_used
    is_out = ~used
    before, pos_before = residuals(nominal, np.ones(len(q), dtype=bool))
    after, pos_after = residuals(calibrated, used)
    dof = 3 * used.sum() - 3 * len(groups) - free.size
    sigma = float(np.sqrt(np.sum(after[used] ** 2) / max(dof, 1)))
    cov = sigma ** 2 * np.linalg.inv(Js[:, free].T @ Js[:, free])
    std = np.zeros(len(layout))
    std[free] = np.sqrt(np.diag(cov)) * scales[free]  # p = scales * x

    units = layout.display_units()
    disp = layout.to_display
    parameters = []
    for k, name in enumerate(layout.names):
        ident = k in set(free.tolist())
        if ident:
            status, reason, partner = "identified", "identified", None
        elif base[k]:
            status, reason, partner = "fixed", "absorbed by the base", None
        elif scale_fixed[k]:
            status, reason, partner = "fixed", "overall scale without a length reference", None
        else:
            status, reason, partner = "fixed", "redundant with another parameter", \
                layout.names[int(free[np.argmax(np.abs(Js[:, free].T @ Js[:, k]))])]
        bound = 20.0 if units[k] == "mm" else 5.0
        parameters.append({
            "name": name, "unit": units[k], "nominal": float(disp(p_nom)[k]),
            "correction": float(disp(p_cal - p_nom)[k]) if ident else 0.0,
            "calibrated": float(disp(p_cal)[k]), "std": float(disp(std)[k]) if ident else None,
            "status": status, "reason": reason, "partner": partner,
            "at_bound": bool(ident and abs(disp(p_cal - p_nom)[k]) >= bound),
            "bound": [-bound, bound]})

    # validation: adjacent holes' centres (3rd touch and averaged) vs the known spacing
    pairs = []
    holes = {(pl, h): idx for pl, h, idx in groups}
    for pl in dict.fromkeys(exp.placement.tolist()):
        for a, b in plate.adjacent_pairs():
            ia, ib = holes[(pl, a)], holes[(pl, b)]
            spacing = float(np.linalg.norm(np.subtract(plate.holes[a], plate.holes[b])))
            row = {"placement": pl, "hole_a": a, "hole_b": b, "spacing_mm": spacing}
            for tag, pos in (("before", pos_before), ("after", pos_after)):
                third = abs(np.linalg.norm(pos[ia[2]] - pos[ib[2]]) - spacing)
                mean = abs(np.linalg.norm(pos[ia].mean(0) - pos[ib].mean(0)) - spacing)
                row[f"{tag}_third_mm"], row[f"{tag}_mean_mm"] = float(third), float(mean)
            pairs.append(row)

    def stat(key):
        v = np.array([p[key] for p in pairs])
        return {"mean": float(v.mean()), "max": float(v.max())}

    summary = {"before_third": stat("before_third_mm"), "after_third": stat("after_third_mm"),
               "before_mean": stat("before_mean_mm"), "after_mean": stat("after_mean_mm"),
               "leave_one_out_after": None}

    touches = [{"line": k + 2, "placement": str(exp.placement[k]), "hole": str(exp.hole[k]),
                "touch": int(exp.touch[k]), "residual_before_mm": float(before[k]),
                "residual_after_mm": float(after[k]), "outlier": bool(is_out[k]),
                "better_hole": None} for k in range(len(q))]
    outliers = [{"line": t["line"], "placement": t["placement"], "hole": t["hole"],
                 "touch": t["touch"], "residual_mm": t["residual_after_mm"],
                 "better_hole": None} for t in touches if t["outlier"]]

    truth_doc = None
    if with_truth:
        qw = random_configurations(nominal, 300, rng)
        pt = sphere_positions(truth, qw)
        e_nom = _rigid_error(sphere_positions(nominal, qw), pt)
        e_cal = _rigid_error(sphere_positions(calibrated, qw), pt)
        truth_doc = {"file": "truth.yaml", "region": "workspace",
                     "nominal": {"rms_mm": float(np.sqrt(np.mean(e_nom ** 2))),
                                 "max_mm": float(e_nom.max())},
                     "model": {"rms_mm": float(np.sqrt(np.mean(e_cal ** 2))),
                               "max_mm": float(e_cal.max())}}
    J_free = Js[:, free]
    # predicted 1-sigma scatter of the touches' positions about their holes, mm
    Jr = Js[:, free].reshape(len(q), 3, free.size)
    pred = np.sqrt(np.einsum("nij,jk,nik->n", Jr, cov, Jr))
    return {
        "optcal_version": "0.1.0", "created": "2026-12-14T22:10:00Z",
        "robot": {"name": nominal.name, "file": f"{nominal.name}.yaml"},
        "data": {"file": "touches.csv", "touches": int(len(q)), "holes": len(groups),
                 "placements": list(dict.fromkeys(exp.placement.tolist())),
                 "dropped_holes": []},
        "method": "nlp",
        "plate": {"file": "six_hole.yaml", "used_pattern": False},
        "parameters": parameters,
        "identifiability": {"rank": rank, "n_parameters": len(layout), "tolerance": tol,
                            "singular_values": [float(v) for v in sv],
                            "scale_observable": bool(nominal.has_prismatic),
                            "observability": _indices(np.linalg.svd(J_free, compute_uv=False),
                                                      len(q))},
        "fit": {"loss": "huber", "noise_sigma_mm": sigma,
                "rms_before_mm": float(np.sqrt(np.mean(before ** 2))),
                "rms_after_mm": float(np.sqrt(np.mean(after[used] ** 2))),
                "max_after_mm": float(after[used].max()), "n_used": int(used.sum())},
        "touches": touches,
        "outliers": outliers,
        "validation": {"pairs": pairs, "summary": summary},
        "uncertainty": {"workspace_mm": {"mean": float(pred.mean()), "max": float(pred.max())},
                        "plate_mm": {"mean": float(pred.mean()), "max": float(pred.max())}},
        "truth": truth_doc,
        "solver": {"name": "ipopt", "status": "Solve_Succeeded", "success": True,
                   "iterations": 14, "time_s": 0.031, "refits": int(is_out.any())},
        "warnings": ([] if nominal.has_prismatic else
                     ["no prismatic joint and no plate pattern: the overall scale is not "
                      "observable; calibrated lengths keep the nominal's scale"]),
    }


def plan_result(nominal: Robot, plate, seed: int = 0, random_count: int = 12) -> dict:
    """A plan dict from reachable random touches of the nominal robot; its indices against
    those of ``random_count`` other random plans."""
    rng = np.random.default_rng(seed)
    big = simulate_touches(nominal, plate, rng, touches=5 * (random_count + 1), seat_noise=0.0,
                           joint_noise=0.0)
    plans = []
    for k in range(random_count + 1):  # plan k: touches 5k+1 .. 5k+5 of every hole
        rows = np.flatnonzero((big.touch > 5 * k) & (big.touch <= 5 * k + 5))
        plans.append(replace(big, placement=big.placement[rows], hole=big.hole[rows],
                             touch=big.touch[rows] - 5 * k, q_recorded=big.q_recorded[rows],
                             q_true=big.q_true[rows], directions=big.directions[rows],
                             seated_true=big.seated_true[rows]))
    reach = float(np.linalg.norm(sphere_positions(nominal, plans[0].q_true), axis=1).max())

    def indices(exp):
        groups = _groups(exp.placement, exp.hole)
        Js, _ = _scatter_jacobian(nominal, exp.q_true, groups, reach)
        sv = np.linalg.svd(Js, compute_uv=False)
        sv = sv[sv > 1e-8 * sv[0]]
        out = _indices(sv, len(exp.q_true))
        out["log_det"] = float(2 * np.sum(np.log(sv)))
        # predicted 1-sigma (0.01 mm noise) of the fitted positions of the touches, mm
        C = np.linalg.pinv(Js.T @ Js, rcond=1e-8, hermitian=True)
        per = np.einsum("ij,jk,ik->i", Js, C, Js).reshape(-1, 3).sum(axis=1)
        out["hole_points_workspace_mm"] = float(0.01 * math.sqrt(max(per.max(), 0.0)))
        out["hole_points_plate_mm"] = float(0.01 * math.sqrt(max(per.mean(), 0.0)))
        return out

    all_idx = [indices(e) for e in plans]
    # the "plan" is the best of the draws by log det (a stand-in for the optimiser's choice)
    best = int(np.argmax([d["log_det"] for d in all_idx]))
    plan_exp, plan_idx = plans[best], all_idx[best]
    rand = [d for k, d in enumerate(all_idx) if k != best]
    keys = list(plan_idx)

    def pick(fun):
        return {k: float(fun([d[k] for d in rand])) for k in keys}

    better_low = {"hole_points_workspace_mm", "hole_points_plate_mm"}
    best_d = {k: (min if k in better_low else max)([d[k] for d in rand]) for k in keys}
    worst_d = {k: (max if k in better_low else min)([d[k] for d in rand]) for k in keys}
    q_file = nominal.to_file_units(plan_exp.q_true)
    axes = stylus_directions(nominal, plan_exp.q_true)
    spheres = sphere_positions(nominal, plan_exp.q_true)
    touches = []
    for k in range(len(q_file)):
        pl = str(plan_exp.placement[k])
        tilt = float(np.degrees(tilt_of(plate, pl, axes[k:k + 1])[0]))
        touches.append({"placement": pl, "hole": str(plan_exp.hole[k]),
                        "touch": int(plan_exp.touch[k]), "q": [float(v) for v in q_file[k]],
                        "tilt_deg": tilt, "axis": [float(v) for v in axes[k]],
                        "sphere": [float(v) for v in spheres[k]], "branch": "elbow up"})
    bound = plan_idx["log_det"] + 1.5
    return {
        "optcal_version": "0.1.0", "created": "2026-12-14T22:30:00Z",
        "robot": {"name": nominal.name, "file": f"{nominal.name}.yaml"},
        "plate": {"name": plate.name, "file": "six_hole.yaml"},
        "criterion": "D", "touches_per_hole": 5, "candidates_per_hole": 200, "seed": seed,
        "joint_names": list(nominal.joint_names),
        "joint_units": ["deg" if j.is_revolute else "mm" for j in nominal.joints],
        "touches": touches,
        "indices": {"plan": plan_idx,
                    "random": {"count": len(rand), "median": pick(np.median), "best": best_d,
                               "worst": worst_d}},
        "relaxation": {"criterion": "D", "bound": bound, "rounded": plan_idx["log_det"] - 0.8,
                       "exchanged": plan_idx["log_det"], "gap": 1.5},
        "noise_mm": 0.01,
        "timing_s": {"candidates": 0.8, "relaxation": 0.4, "exchange": 0.2, "total": 1.4},
    }


