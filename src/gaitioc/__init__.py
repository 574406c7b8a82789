"""gaitioc: inverse optimal control of human gait with musculoskeletal models."""
__version__ = "0.1.0"
