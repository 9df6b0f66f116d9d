"""What one control step did: the status codes shared by the Python and the C controller.

``OK``; ``REFERENCE_CLIPPED`` (the reference window left the joint limits and was clipped
into them; u is the MPC solution for the clipped window); ``QP_BUDGET`` (the QP solver spent
its iteration budget ``qp_max_iter`` or returned no usable step: u is the torque of the
previous plan shifted by one sample, rolled out from the new estimate, which keeps the motion
going); ``BAD_MEASUREMENT`` (a NaN or Inf in the measurement, or a flat state that is not
finite: u is the gravity torque ``g(q) + d`` at the last valid measured q, 0 if there was
none); ``BAD_REFERENCE`` (NaN or Inf in the reference) and ``QP_FAILED`` (the torque of the
plan is not finite; the plan is reset): u is the motor-side gravity compensation with damping
``u = g(q) + d - D_fb theta'`` at the estimate; ``BEYOND_ENVELOPE`` (the step would be ``OK``
or ``REFERENCE_CLIPPED``, but the innovation monitor is above ``MPCOptions.envelope_limit``:
the encoders or the robot are not what the filter assumes, e.g. more noise or an unknown
delay; u is the MPC's torque, the controller carries on). Every returned u is clipped to
``|u| <= u_max``.
"""

from __future__ import annotations

import enum


class MPCStatus(enum.IntEnum):
    """What :meth:`MPCController.step` did (the same codes are returned by the C ``step``)."""

    OK = 0
    REFERENCE_CLIPPED = 1
    BAD_MEASUREMENT = 2
    BAD_REFERENCE = 3
    QP_FAILED = 4
    QP_BUDGET = 5
    BEYOND_ENVELOPE = 6
