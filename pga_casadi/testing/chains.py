"""Generated serial chains, for tests and scaling benchmarks.

``random_chain(n)`` builds a ``pinocchio.Model`` of n joints whose axes are not aligned with any
frame axis (``JointModelRevoluteUnaligned`` / ``JointModelPrismaticUnaligned``), with random
placements and physically valid random inertias; wrap it with ``RobotModel.from_pinocchio``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def random_chain(
    n: int,
    seed: int = 0,
    joint_types: Sequence[str] | None = None,
    prismatic_every: int = 3,
    gravity=(0.0, 0.0, -9.81),
):
    """A random serial chain as a ``pinocchio.Model``.

    ``joint_types`` (``"revolute"``/``"prismatic"`` per joint) defaults to revolute joints with
    every ``prismatic_every``-th joint prismatic (``prismatic_every=0``: all revolute).
    Placements are random rotations with offsets of about 0.2 m; masses 0.5-3 kg with random
    centres of mass and positive definite inertias satisfying the triangle inequality.
    """
    import pinocchio as pin

    if n < 1:
        raise ValueError(f"a chain needs at least one joint, got n = {n}")
    rng = np.random.default_rng(seed)
    if joint_types is None:
        joint_types = [
            "prismatic" if prismatic_every and (i + 1) % prismatic_every == 0 else "revolute"
            for i in range(n)
        ]
    if len(joint_types) != n:
        raise ValueError(f"joint_types has {len(joint_types)} entries for n = {n}")
    model = pin.Model()
    model.name = f"random_chain_{n}"
    parent = 0
    for i, kind in enumerate(joint_types):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        placement = pin.SE3(_random_rotation(rng), rng.uniform(-0.2, 0.2, size=3))
        if kind == "revolute":
            joint = pin.JointModelRevoluteUnaligned(axis)
        elif kind == "prismatic":
            joint = pin.JointModelPrismaticUnaligned(axis)
        else:
            raise ValueError(f"joint {i + 1}: unknown type '{kind}'")
        jid = model.addJoint(
            parent, joint, placement, f"joint{i + 1}",
            np.full(1, 100.0), np.full(1, 10.0), np.full(1, -3.0), np.full(1, 3.0),
        )
        mass = rng.uniform(0.5, 3.0)
        com = rng.uniform(-0.1, 0.1, size=3)
        principal = rng.uniform(0.01, 0.1, size=3)
        principal[2] = min(principal[2], principal[0] + principal[1] - 1e-3)  # triangle inequality
        R = _random_rotation(rng)
        inertia = R @ np.diag(principal) @ R.T
        model.appendBodyToJoint(jid, pin.Inertia(mass, com, inertia), pin.SE3.Identity())
        parent = jid
    model.gravity.linear = np.asarray(gravity, dtype=float)
    return model
