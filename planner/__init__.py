"""Visual model-predictive control with VP-GO."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
