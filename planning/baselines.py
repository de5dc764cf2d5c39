"""What a plan is measured against: random plans, an operator's hand, one branch per hole.

- Random plans (``random_selections``): K candidates per hole drawn uniformly from the
  uniformly sampled candidates (stylus directions uniform on the tilt cap, uniform spin,
  every arm branch; never the design's rim candidates).
- An operator's hand (``operator_selections``): what a person does without a plan, and what
  ``optcal simulate`` without ``--plan`` simulates: stylus orientations at random within the
  tilt cone, all on ONE arm branch per placement. From the candidates: the placement's most
  common branch (the posture from which most of the cap is reached), K random uniform
  candidates per hole on it (a hole with fewer than K there takes the rest from the others).
  ``operator_touches`` draws the same with ``optcal.simulate.simulate_touches`` on the
  nominal robot (exactly what ``optcal simulate`` does; slower), for the benchmark.
- ``single_branch_comparison``: the design's exchange kept to each hole's most common branch,
  to show what mixing branches gains.
"""

from __future__ import annotations

import numpy as np

from optcal.files.plate import Plate
from optcal.model.robot import Robot
from optcal.simulate import simulate_touches
from planning.candidates import CandidateSet
from planning.criteria import Criterion
from planning.design import DesignResult, exchange, round_weights, whiten
from planning.information import GroupBlocks

SINGLE_BRANCH_SWEEPS = 4  # exchange sweeps of the single-branch comparison (information only)


def random_selections(candidates: CandidateSet, K: int, count: int,
                      rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` random plans: K distinct candidates per hole drawn uniformly from the
    uniformly sampled candidates (``CandidateSet.uniform``: stylus directions uniform on the
    tilt cap, uniform spin, never the planner's extra rim candidates)."""
    out = []
    for _ in range(count):
        out.append(np.concatenate([rng.choice(candidates.uniform_members(g), K,
                                              replace=False)
                                   for g in range(len(candidates.groups))]))
    return out


def operator_branches(candidates: CandidateSet) -> dict[str, str]:
    """{placement: its most common arm branch among the uniform candidates}."""
    c = candidates
    out = {}
    for name in dict.fromkeys(pl for pl, _ in c.groups):
        rows = np.flatnonzero((c.placement == name) & c.is_uniform)
        labels, counts = np.unique(c.branch[rows].astype(str), return_counts=True)
        out[name] = str(labels[np.argmax(counts)])
    return out


def operator_selections(candidates: CandidateSet, K: int, count: int,
                        rng: np.random.Generator) -> list[np.ndarray]:
    """``count`` plans of an operator's hand (the module's docstring) from the candidates."""
    c = candidates
    branch = operator_branches(c)
    out = []
    for _ in range(count):
        sel = []
        for g, (name, _) in enumerate(c.groups):
            rows = c.uniform_members(g)
            on = rows[c.branch[rows].astype(str) == branch[name]]
            pick = rng.choice(on, min(K, len(on)), replace=False)
            if len(pick) < K:
                rest = np.setdiff1d(rows, pick)
                pick = np.concatenate([pick, rng.choice(rest, K - len(pick), replace=False)])
            sel.append(np.sort(pick))
        out.append(np.concatenate(sel))
    return out


def operator_touches(robot: Robot, plate: Plate, K: int, rng: np.random.Generator
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """An operator's hand as ``optcal simulate`` without ``--plan`` touches, on the nominal
    robot without noise: (q (N, n), placement (N,), hole (N,), seated points (N, 3))."""
    exp = simulate_touches(robot, plate, rng, touches=K, seat_noise=0.0, joint_noise=0.0)
    return exp.q_true, exp.placement, exp.hole, exp.seated_true


def single_branch_comparison(blocks: GroupBlocks, cand: CandidateSet, K: int,
                             criterion: Criterion, gram: np.ndarray, result: DesignResult,
                             indices_of) -> dict:
    """The same exchange restricted to each hole's most common arm branch, to show what
    mixing branches gains (values of the exact criterion, natural units; ``indices_of(sel)``
    gives a selection's indices)."""
    allowed = np.zeros(len(cand), dtype=bool)
    for g in range(len(cand.groups)):
        rows = cand.members(g)
        labels, counts = np.unique(cand.branch[rows].astype(str), return_counts=True)
        if counts.max() >= K:
            allowed[rows[cand.branch[rows].astype(str) == labels[np.argmax(counts)]]] = True
        else:
            allowed[rows] = True
    sub = np.flatnonzero(allowed)
    wb, T = whiten(blocks, cand.group, K)
    w = result.weights[sub]
    start = round_weights(w + 1e-9 * np.arange(len(sub))[::-1], cand.group[sub], K,
                          cand.direction[sub])
    ex = exchange(wb.subset(sub), cand.group[sub], start, K, criterion, gram,
                  cand.direction[sub], T=T, max_sweeps=SINGLE_BRANCH_SWEEPS)
    single = indices_of(sub[ex.selection])
    used = cand.branch[result.selection].astype(str)
    per_hole = [len(set(used[cand.group[result.selection] == g]))
                for g in range(len(cand.groups))]
    return {"plan_branches": int(len(set(used))),
            "plan_branches_per_hole_max": int(max(per_hole)),
            "mixed_value": float(result.exchanged), "single_branch_value": float(ex.value),
            "single_branch_pred_std_mm": float(single["pred_std_mm"])}
