"""FINO-Net failure monitor: features, model, datasets, training, evaluation, streaming inference.

Kept free of heavy imports so that `import monitor` (and `fino-twin --help`) stays fast; import the
submodules you need, e.g. `from monitor.train import TrainConfig, train`. Never imports pybullet or twin.
"""
