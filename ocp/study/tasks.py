"""Start/goal pairs of a study: given, or a seeded generator of reachable tasks.

"Reachable" here means three checks on each end configuration, all cheap:

* inside the joint position limits with a margin: q is drawn uniformly from
  ``[lower + margin (upper - lower), upper - margin (upper - lower)]``;
* free of self-collision, when the robot has collision geometry (example-robot-data robots
  and the ``franka_panda`` preset): Pinocchio's ``computeCollisions`` on the collision model,
  with the pairs the robot's SRDF disables removed and, always, the pairs of geometries on
  the same or on adjacent links (they touch by construction);
* held at rest by every actuator of the grid: at rest the spring carries gravity,
  ``tau = g(q)``, and the motor holds it, ``u = tau``; with every payload of the grid,
  ``|u| <= (1 - holding_margin) torque_limit``, ``|tau| <= (1 - holding_margin)
  spring_torque_limit`` and ``|tau| / K <= (1 - holding_margin) deflection_limit`` at every
  grid point (g(q) from Pinocchio's ``rnea``). So the same tasks are admissible at every
  grid point and a failure is the motion's, not the data's.

A pair is kept if its ends are reachable and ``max_j |q_goal - q_start| >= min_distance``. The
collision check covers the two ends, not the path between them (the OCP has no collision
constraints). The draw is numpy's PCG64 from ``seed``: the same study gives the same tasks on
every machine.
"""

from __future__ import annotations

import numpy as np

from .robots import make_sea, position_bounds, study_payload

DEFAULTS = {"count": 10, "seed": 0, "margin": 0.1, "min_distance": 0.3, "collision": "auto",
            "holding_margin": 0.05}
MAX_DRAWS_PER_TASK = 1000


class SelfCollision:
    """Self-collision test of configurations of an example-robot-data robot (module docstring).

    Parameters
    ----------
    name
        example-robot-data name, e.g. ``"panda"``.
    joint_names
        The joint names of the :class:`pga_casadi.RobotModel` the configurations belong to;
        the model's other joints are locked at their neutral position (as ``RobotModel``
        locks them).
    """

    def __init__(self, name: str, joint_names):
        import pinocchio as pin
        from example_robot_data import robots_loader

        if name not in robots_loader.ROBOTS:
            raise ValueError(f"no example-robot-data loader named '{name}'")
        loader = robots_loader.ROBOTS[name]()
        model, geom = loader.robot.model, loader.robot.collision_model
        ids = [j for j in range(1, model.njoints) if model.names[j] not in joint_names]
        if ids:
            model, geom = pin.buildReducedModel(model, geom, ids, pin.neutral(model))
        names = [model.names[j] for j in range(1, model.njoints)]
        if names != list(joint_names):
            raise ValueError(f"collision model joints {names} differ from the robot's {joint_names}")
        geom.addAllCollisionPairs()
        if loader.srdf_path:
            pin.removeCollisionPairs(model, geom, loader.srdf_path)
        parents = model.parents
        for k in reversed(range(len(geom.collisionPairs))):
            pair = geom.collisionPairs[k]
            a = geom.geometryObjects[pair.first].parentJoint
            b = geom.geometryObjects[pair.second].parentJoint
            if a == b or parents[a] == b or parents[b] == a:
                geom.removeCollisionPair(pair)
        self.pairs = len(geom.collisionPairs)
        self._pin, self._model, self._geom = pin, model, geom
        self._data, self._gdata = model.createData(), pin.GeometryData(geom)

    def __call__(self, q: np.ndarray) -> bool:
        """True if configuration q (n) collides."""
        return bool(self._pin.computeCollisions(self._model, self._data, self._geom,
                                                self._gdata, np.asarray(q, dtype=float), True))


def _collision_checker(study, mode):
    spec = study.robot_spec
    if mode is False:
        return None, "off"
    if "urdf" in spec:
        if mode is True:
            raise ValueError("study [tasks]: collision = true needs an example-robot-data robot "
                             "or a preset (a URDF's meshes are not resolved here)")
        return None, "off (URDF robot)"
    name = "panda" if "preset" in spec else spec["example_robot_data"]
    checker = SelfCollision(name, study.robot.joint_names)
    if checker.pairs == 0:
        if mode is True:
            raise ValueError(f"study [tasks]: robot '{name}' has no pair of non-adjacent links "
                             f"with collision geometry to check")
        return None, "off (no non-adjacent link pair)"
    return checker, f"{checker.pairs} pairs"


def holding_check(study, margin: float):
    """Function q -> None if every grid point holds q at rest, else the reason (module
    docstring)."""
    import pinocchio as pin

    robot, n = study.robot, study.robot.n
    points = study.points()
    models = {}
    for point in points:
        mass = study.payload_at(point)["mass"]
        if mass not in models:
            model = study_payload(robot, study.payload_at(point)).attach(robot).pinocchio_model
            models[mass] = (model, model.createData())
    seas = [(study.payload_at(p)["mass"], make_sea(study.sea_at(p), n)) for p in points]
    keep = 1.0 - margin

    def check(q):
        taus = {m: pin.rnea(model, data, robot.pinocchio_configuration(q), np.zeros(n),
                            np.zeros(n)) for m, (model, data) in models.items()}
        for mass, sea in seas:
            tau = np.abs(taus[mass])
            for name, value, limit in (("u", tau, sea.torque_limit),
                                       ("spring_torque", tau, sea.spring_torque_limit),
                                       ("deflection", tau / sea.stiffness, sea.deflection_limit)):
                if limit is not None and np.any(value > keep * limit):
                    return name
        return None

    return check


def generate_pairs(study) -> tuple[list, dict]:
    """The study's (q_start, q_goal) pairs and a report of the generator's draws.

    Returns
    -------
    pairs
        list of (q_start, q_goal), each a list of n floats [rad or m].
    report
        ``{"mode": "given" | "random", "draws", "rejected": {reason: count}, "collision"}``.

    Raises
    ------
    ValueError
        for bad ``[tasks]`` entries, pairs of the wrong size, or when the generator finds
        fewer than ``count`` pairs in ``1000 count`` draws.
    """
    options = {**DEFAULTS, **study.task_options}
    n = study.robot.n
    if "pairs" in study.task_options:
        pairs = study.task_options["pairs"]
        if not isinstance(pairs, list) or not pairs:
            raise ValueError("study [tasks]: pairs must be a non-empty list of [q_start, q_goal]")
        out = []
        for i, pair in enumerate(pairs):
            if np.shape(pair) != (2, n):
                raise ValueError(f"study [tasks]: pairs[{i}] must be [q_start, q_goal] with {n} "
                                 f"values each, got shape {np.shape(pair)}")
            out.append(([float(v) for v in pair[0]], [float(v) for v in pair[1]]))
        return out, {"mode": "given", "pairs": len(out)}
    count, seed = options["count"], options["seed"]
    margin, min_distance = float(options["margin"]), float(options["min_distance"])
    if isinstance(count, bool) or not isinstance(count, int) or count < 1:
        raise ValueError(f"study [tasks]: count must be an integer >= 1, got {count!r}")
    if not 0.0 <= margin < 0.5:
        raise ValueError(f"study [tasks]: margin must be in [0, 0.5), got {margin}")
    if not 0.0 <= options["holding_margin"] < 1.0:
        raise ValueError("study [tasks]: holding_margin must be in [0, 1)")
    if options["collision"] not in (True, False, "auto"):
        raise ValueError(f"study [tasks]: collision must be true, false or \"auto\", "
                         f"got {options['collision']!r}")
    lo, hi = position_bounds(study.limits)
    bad = ~(np.isfinite(lo) & np.isfinite(hi))
    if np.any(bad):
        j = int(np.flatnonzero(bad)[0])
        raise ValueError(f"study [tasks]: joint '{study.robot.joint_names[j]}' has no finite "
                         f"position limit to draw tasks in; give [limits] position")
    width = hi - lo
    if min_distance > np.max((1 - 2 * margin) * width):
        raise ValueError(f"study [tasks]: min_distance {min_distance} is larger than every "
                         f"joint's range inside the margin")
    collides, collision = _collision_checker(study, options["collision"])
    holds = holding_check(study, float(options["holding_margin"]))
    rng = np.random.default_rng(seed)
    rejected = {"collision": 0, "holding": 0, "distance": 0}

    def draw():
        while True:
            q = rng.uniform(lo + margin * width, hi - margin * width)
            nonlocal draws
            draws += 1
            if draws > MAX_DRAWS_PER_TASK * count:
                raise ValueError(f"study [tasks]: {draws - 1} draws gave only {len(pairs)} of "
                                 f"{count} reachable pairs (rejected: {rejected}); relax margin, "
                                 f"min_distance, holding_margin or the limits")
            if collides is not None and collides(q):
                rejected["collision"] += 1
                continue
            if holds(q) is not None:
                rejected["holding"] += 1
                continue
            return q

    pairs, draws = [], 0
    while len(pairs) < count:
        q0 = draw()
        q1 = draw()
        if np.max(np.abs(q1 - q0)) < min_distance:
            rejected["distance"] += 1
            continue
        pairs.append((q0.tolist(), q1.tolist()))
    return pairs, {"mode": "random", "draws": draws, "rejected": rejected,
                   "collision": collision, "seed": seed}
