"""ARRC-BT: retrieval-augmented behaviour-tree control of an xArm 850 cell and its PyBullet twin."""

__version__ = "0.1.0"
