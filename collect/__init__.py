"""PandaGrasp-style data collection (semantic actions over the simulated Panda)."""

import sim  # noqa: F401  (first: sim sets MUJOCO_GL before anything imports MuJoCo)
