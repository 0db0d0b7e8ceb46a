"""fino-twin's simulation: a PyBullet Baxter that executes, and fails, the FINO-Net tabletop actions.

This package never imports torch: it produces episodes and knows nothing of networks. Importing it is cheap
(`twin.labels` loads nothing else); PyBullet is loaded, with its banner silenced, by `twin.bullet` when a
module that simulates is imported.
"""
