"""PandaGrasp-style data collection (semantic actions over the simulated Panda)."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
