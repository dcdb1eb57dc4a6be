"""Flow control through LeRobot's remote inference (Zenoh): the policy on a GPU machine, the person
at the robot.

``lerobot-flowcontrol policy-server`` is ``lerobot-policy-server`` (same :class:`ServerConfig`
flags and config file) whose policy runner steers: :class:`~.server.SteeringRunner` wraps LeRobot's
``PolicyRunner``. The robot side is ``lerobot-rollout --inference.type=remote`` with the
``flowcontrol_tap`` robot and ``--robot.key_source``; the steering travels as declared components
of ``observation.state`` (:mod:`lerobot_flowcontrol.teleop.remote_steering`).

The wrapper exists because LeRobot 0.7's server builds its ``PolicyRunner`` itself, with no seam for
another, and that runner admits exactly the policy's input features: the steering components and
the action's ``steer.epoch`` are declared on the wire and taken off before the policy sees the
observation. Importing this package imports nothing of LeRobot's; only the command does.
"""
