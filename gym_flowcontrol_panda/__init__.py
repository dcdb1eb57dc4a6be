"""The gymnasium namespace ``gym_flowcontrol_panda``: importing it registers its ids, nothing else.

LeRobot 0.7 builds an env from its id in whichever process runs it (``lerobot-eval``'s env
workers too), importing the module the id's namespace names when the id is unknown there, as
for ``gym_aloha`` or ``gym_pusht``.
"""

from lerobot_flowcontrol.sim import register_gym_envs

register_gym_envs()
