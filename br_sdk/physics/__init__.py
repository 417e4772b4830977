"""Physics stage: is a robot motion executable? (issue 17)

- :mod:`br_sdk.physics.contacts`: the contact schedule (which sole points stand on the ground, per frame);
- :mod:`br_sdk.physics.feasibility`: the dynamic-feasibility verdict of a motion (inverse dynamics, contact
  forces by a QP per frame, residual wrench, torque ratios, friction, centre of pressure);
- :mod:`br_sdk.physics.tracker`: closed-loop execution in MuJoCo (when installed).

Docs: ``docs/physics.md``.
"""
