"""fino-twin's simulation: a PyBullet Baxter that executes, and fails, the FINO-Net tabletop actions.

This package never imports torch: it produces episodes and knows nothing of networks.
"""

from twin import bullet as _bullet  # noqa: F401  imports pybullet with its start-up banner silenced
