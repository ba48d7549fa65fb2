"""VLCP-Gym: LIBERO-style manipulation tasks on MuJoCo with a Franka Panda.

``import vlcp_gym`` registers the environments (``VLCP/ObjectPicks-v0``, ...) and
nothing else; it picks a headless GL backend for MuJoCo when ``MUJOCO_GL`` is unset.
"""

from vlcp_gym.gl_backend import select_gl_backend

select_gl_backend()  # before anything imports mujoco

from vlcp_gym.registration import list_tasks, register_all  # noqa: E402

register_all()

__all__ = ["list_tasks"]
