"""Avoid Everything (Fishman et al., CoRL 2024) as LeRobot software.

Layers (lower never import higher): `robot` and `geometry` (plain torch/numpy), `collision`, then the scenes,
expert, policy, sim, evaluation, fine-tuning and real-robot packages. Importing this package is cheap and needs
no optional dependency (LeRobot imports it in every CLI): subpackages are imported on first use.
"""

__version__ = "0.1.0"
