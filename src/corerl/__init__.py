"""corerl: preference-aligned RL with combined formal and residual rewards (CoRe)."""

from corerl.tasks.render import select_gl_backend

select_gl_backend()  # before anything imports mujoco

__version__ = "0.1.0"
