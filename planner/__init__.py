"""Visual model-predictive control with VP-GO."""

import sim  # noqa: F401  (first: sim sets MUJOCO_GL before anything imports MuJoCo)
